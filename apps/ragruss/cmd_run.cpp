// `ragruss run`: an experiment file's steps as child processes of this binary, cached by key.
#include <unistd.h>

#include <iostream>

#include "cli.h"
#include "ragruss/core/error.h"
#include "ragruss/experiment/runner.h"

namespace {

struct Args {
  std::string experiment;
  std::string from, only;
  bool force = false, dry_run = false;
  std::string runs_dir = "runs";
};

// The subcommands registered beside `run`, with their long options, read from the parsed CLI.
ragruss::experiment::CommandTable command_table(const CLI::App& root) {
  ragruss::experiment::CommandTable table;
  for (const CLI::App* sub : root.get_subcommands([](const CLI::App*) { return true; })) {
    auto& flags = table[sub->get_name()];
    for (const CLI::Option* opt : sub->get_options())
      for (const auto& name : opt->get_lnames()) flags[name] = opt->get_type_size_max() > 0;
  }
  return table;
}

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.app
      ->add_option("experiment", args.experiment,
                   "experiment file: a path, or a shipped one such as experiments/mini.yaml")
      ->required();
  cmd.app->add_option("--from", args.from, "run this step and the ones after it (earlier steps must be finished)");
  cmd.app->add_option("--only", args.only, "run only this step (its inputs must be finished)")->excludes("--from");
  cmd.app->add_flag("--force", args.force,
                    "re-run the selected steps even when done (old folders move to <step>.previous/)");
  cmd.app->add_flag("-n,--dry-run", args.dry_run, "print the plan (run / skip, and why); change nothing on disk");
  cmd.app->add_option("--runs-dir", args.runs_dir, "outputs go to <runs-dir>/<experiment name>/<step>/")
      ->capture_default_str();
  cmd.app->footer(
      "An experiment file (format: ragruss.experiment) lists named steps in run order; each is a ragruss\n"
      "command with its config file, --set overrides, flags (args) and inputs named ${step} (that step's\n"
      "folder; ${step}/file inside it), or `path: DIR` for existing data (real volumes). See experiments/README.md.\n"
      "--set addresses the experiment file itself, by key path (step names are letters, digits and _;\n"
      "in args, write a flag's - as _):\n"
      "  --set params.seed=1                          a parameter used as ${params.seed}\n"
      "  --set steps.train_retriever.set.epochs=3     the step's own --set epochs=3\n"
      "  --set steps.phantom.args.subjects=4          the step's --subjects 4\n"
      "  --set steps.features.config=my.yaml          the step's --config\n"
      "  --set name=mini_seed1                        another output folder\n"
      "  --set steps.phantom.path=/data/volumes       existing data (real volumes) instead of the step\n"
      "A step is skipped when its key (command, arguments, the contents of the files they name, its inputs'\n"
      "manifests) is unchanged and its manifest.json exists; an unfinished one resumes in place; one with\n"
      "another key runs again after its folder moves to <step>.previous/. --threads, --quiet and\n"
      "--log-level pass to every step and are not part of the key.");
  cmd.run = [&cmd] {
    RAGRUSS_CHECK(cmd.common.config_file.empty(), "run takes the experiment file as its argument, not --config");
    ragruss::experiment::ExperimentRequest r;
    r.experiment_file = args.experiment;
    r.sets = cmd.common.sets;
    r.from_step = args.from;
    r.only_step = args.only;
    r.force = args.force;
    r.dry_run = args.dry_run;
    r.runs_dir = args.runs_dir;
    char exe[4096];
    const ssize_t n = ::readlink("/proc/self/exe", exe, sizeof exe - 1);
    RAGRUSS_CHECK(n > 0, "run: cannot find the ragruss executable (/proc/self/exe)");
    r.binary = std::string(exe, static_cast<std::size_t>(n));
    r.commands = command_table(*cmd.app->get_parent());
    if (cmd.app->count("--threads")) r.child_flags = {"--threads", std::to_string(cmd.common.threads)};
    if (cmd.common.quiet) r.child_flags.push_back("--quiet");
    if (cmd.app->count("--log-level")) {
      r.child_flags.push_back("--log-level");
      r.child_flags.push_back(cmd.common.log_level);
    }
    const auto summary = ragruss::experiment::run_experiment(r);
    (void)summary;
  };
}

const ragruss::app::Registration reg{"run", "run an experiment file's steps in order, skipping those already done",
                                     setup, 5};

}  // namespace
