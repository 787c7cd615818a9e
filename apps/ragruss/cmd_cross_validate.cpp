// `ragruss cross-validate`: train-retriever + eval-topk over K folds of the subjects, with the mean,
// spread and pooled Top@k, so a recipe is judged on every subject instead of one 4-subject split.
#include <iostream>

#include "cli.h"
#include "ragruss/rag/cross_validate.h"

namespace {

struct Args {
  std::string demos, features, workflow;
  std::string recipe = ragruss::app::kDefaultRecipe;
  std::vector<std::string> recipe_sets;
  int folds = 8;
  int k = 2;
  ragruss::app::ExtraTrainingArgs extra;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--demos", args.demos, "the `ragruss demos` folder the dataset was built from");
  cmd.add_input_file("--features", args.features, "features.h5 of a dataset built from those demos with this recipe");
  cmd.app->add_option("--recipe", args.recipe, "dataset recipe (its split is replaced by each fold's)")
      ->capture_default_str();
  cmd.app->add_option("--recipe-set", args.recipe_sets,
                      "recipe override KEY=VALUE (repeatable), as --set on `ragruss dataset`");
  cmd.app->add_option("--folds", args.folds, "number of folds K (subjects dealt round-robin in name order)")
      ->capture_default_str();
  cmd.add_top_k(args.k);
  cmd.add_workflow(args.workflow);
  args.extra.add_to(cmd.app);
  cmd.add_out("output folder: summary.md, summary.json, plan.json, fold_<f>/{dataset,retriever,topk}/");
  cmd.add_seed(0, "the retrievers' seed (overrides the config's)");
  cmd.app->footer(
      "Options (--config/--set): the retriever's, as for train-retriever (configs/train/retriever_tiny.yaml,\n"
      "configs/train/retriever.yaml). Fold f tests subjects f, f + K, f + 2K, ... of the sorted subject list\n"
      "against a retriever trained on all the others. A killed run resumes: finished folds are not retrained.\n"
      "Example: ragruss cross-validate --demos runs/demo/demos --features runs/demo/features/features.h5 \\\n"
      "           --config configs/train/retriever_tiny.yaml --out runs/demo/cv");
  cmd.run = [&cmd] {
    ragruss::rag::CrossValidateRequest r;
    r.demos_dir = args.demos;
    r.features_file = args.features;
    r.out_dir = cmd.common.out;
    r.recipe_file = args.recipe;
    r.recipe_sets = args.recipe_sets;
    r.folds = args.folds;
    r.k = args.k;
    r.workflow_file = args.workflow;
    for (const auto& [d, f] : args.extra.pairs()) r.extra.push_back({d, f});
    r.threads = cmd.common.threads;
    r.options = cmd.options<ragruss::rag::RetrieverTrainOptions>();
    cmd.override_seed(r.options.seed);
    const auto cv = ragruss::rag::run_cross_validate(r);
    std::cout << cv.to_markdown();
  };
}

const ragruss::app::Registration reg{"cross-validate", "Top@k over K folds of the subjects (mean, spread, pooled)",
                                     setup, 56};

}  // namespace
