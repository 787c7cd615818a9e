// `ragruss launch --nproc N -- <command ...>`: data-parallel run on this machine, as torchrun would.
#include "cli.h"
#include "ragruss/core/error.h"
#include "ragruss/train/distributed.h"

namespace {

struct LaunchArgs {
  int nproc = 2;
  std::vector<std::string> command;
};

void setup(ragruss::app::Command& cmd) {
  static LaunchArgs args;
  cmd.app->add_option("--nproc", args.nproc, "processes to start (ranks 0..N-1 on 127.0.0.1)")
      ->capture_default_str()
      ->check(ragruss::app::between(1, 64));
  cmd.app->add_option("command", args.command, "the ragruss command to run in every process, after --")->required();
  cmd.app->footer(
      "Example: ragruss launch --nproc 2 -- train-retriever --dataset ds --features f.h5 --out r\n"
      "Each process gets RANK, LOCAL_RANK, WORLD_SIZE, MASTER_ADDR=127.0.0.1 and a free MASTER_PORT;\n"
      "commands that train read them (as under torchrun) and only rank 0 writes outputs.");
  cmd.reads_options = false;  // every input is a flag
  cmd.run = [] {
    const int code = ragruss::train::launch_local(args.nproc, args.command);
    if (code != 0) throw ragruss::Error("a launched process failed with exit code " + std::to_string(code));
  };
}

const ragruss::app::Registration reg{"launch", "run a command as N data-parallel processes on this machine", setup,
                                     900};

}  // namespace
