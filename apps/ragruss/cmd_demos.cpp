// `ragruss demos`: expert demonstrations over every subject folder (DESIGN section 5).
#include <string>

#include "cli.h"
#include "ragruss/demo/expert.h"

namespace {

struct DemosArgs {
  std::string subjects;
};

void setup(ragruss::app::Command& cmd) {
  static DemosArgs args;
  cmd.add_out("output folder: <out>/<subject>/{frames.h5, trajectory.png}, summary.csv, config.yaml, manifest.json");
  cmd.add_seed(0, "seed of the per-(subject, scan) perturbations (same seed, same frames)");
  cmd.add_input_dir("--subjects", args.subjects, "folder of subject folders (e.g. `ragruss phantom` output)");
  cmd.run = [&cmd] {
    // Options: struct defaults (= configs/demos/default.yaml) <- --config <- --set.
    const auto options = cmd.options<ragruss::demo::DemosOptions>();
    ragruss::demo::run_demos({args.subjects, cmd.common.out, options, cmd.common.seed, cmd.common.threads});
  };
}

const ragruss::app::Registration reg{"demos", "expert demonstrations: perturbed probe trajectories and rendered frames",
                                     setup, 20};

}  // namespace
