// `ragruss phantom`: synthetic volunteers (DESIGN section 3), one subject folder each.
#include <cstddef>
#include <string>

#include "cli.h"
#include "ragruss/phantom/options.h"
#include "ragruss/phantom/phantom.h"

namespace {

struct PhantomArgs {
  std::size_t subjects = 32;
  std::string preset = "default";
};

void setup(ragruss::app::Command& cmd) {
  static PhantomArgs args;
  cmd.add_out("output folder: <out>/vol_NNN/{volume.mha, labels.mha, annotation.yaml, preview/}, subjects.csv");
  cmd.add_seed(0);
  cmd.app->add_option("--subjects", args.subjects, "number of subjects; subject i depends only on (seed, i)")
      ->capture_default_str()
      ->check(ragruss::app::between(1, 100000));
  cmd.app->add_option("--preset", args.preset, "configs/phantom/<preset>.yaml under --config and --set")
      ->capture_default_str()
      ->check(CLI::IsMember({"default", "fast"}));
  cmd.run = [&cmd] {
    const ragruss::phantom::PhantomOptions options = ragruss::phantom::load_options(args.preset, cmd.document());
    ragruss::phantom::PhantomRequest request;
    request.out = cmd.common.out;
    request.subjects = args.subjects;
    request.seed = cmd.common.seed;
    request.threads = cmd.common.threads;
    request.preset = args.preset;
    ragruss::phantom::run_phantom(options, request);
  };
}

const ragruss::app::Registration reg{"phantom", "generate synthetic volunteers (volumes, labels, annotations)", setup,
                                     10};

}  // namespace
