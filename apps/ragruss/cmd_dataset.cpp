// `ragruss dataset`: sliding windows and datasets A, B and C from demonstrations (DESIGN section 6).
#include <string>

#include "cli.h"
#include "ragruss/dataset/dataset.h"

namespace {

struct DatasetArgs {
  std::string demos;
  std::string recipe = ragruss::app::kDefaultRecipe;
  std::string export_llava;
};

void setup(ragruss::app::Command& cmd) {
  static DatasetArgs args;
  cmd.add_out("output folder: frames.h5, a.h5, b_{train,test}.jsonl, c_{train,test}.jsonl, config.yaml, manifest.json");
  auto* seed = cmd.add_seed(0, "overrides the recipe's seed (split, triplets, question choice)");
  cmd.add_input_dir("--demos", args.demos, "a `ragruss demos` output folder");
  cmd.app->add_option("--recipe", args.recipe, "dataset recipe (a path, or a shipped datasets/*.yaml)")
      ->capture_default_str();
  cmd.app->add_option("--export-llava", args.export_llava,
                      "also write PNG frames and LLaVA JSON lists (b_train.json, c_train.json, ...) to this folder");
  cmd.run = [&cmd, seed] {
    // --config/--set address the recipe here (e.g. --set split.test_count=2).
    ragruss::dataset::DatasetRequest o;
    o.demos_dir = args.demos;
    o.recipe_file = cmd.common.config_file.empty() ? args.recipe : cmd.common.config_file;
    o.recipe_sets = cmd.common.sets;
    o.out_dir = cmd.common.out;
    o.export_llava_dir = args.export_llava;
    o.seed_given = seed->count() > 0;
    o.seed = cmd.common.seed;
    o.threads = cmd.common.threads;
    ragruss::dataset::run_dataset(o);
  };
}

const ragruss::app::Registration reg{"dataset", "sliding windows and datasets A (retriever), B (projector), C (ICL QA)",
                                     setup, 30};

}  // namespace
