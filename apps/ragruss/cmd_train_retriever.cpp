// `ragruss train-retriever`: ResMLP with triplet loss over dataset A and cached features.
#include <iostream>

#include "cli.h"
#include "ragruss/rag/steps.h"
#include "ragruss/train/distributed.h"

namespace {

struct Args {
  std::string dataset, features, workflow;
  ragruss::app::ExtraTrainingArgs extra;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--dataset", args.dataset, "dataset folder (a.h5, frames.h5)");
  cmd.add_input_file("--features", args.features, "features.h5 from ragruss features");
  cmd.add_workflow(args.workflow);
  args.extra.add_to(cmd.app);
  cmd.add_out("output folder: retriever.safetensors, retriever.yaml, database/, metrics.jsonl, checkpoint/");
  cmd.add_seed(0, "batch order, triplet choice, initial weights (overrides the config's seed)");
  cmd.app->footer(
      "Options (--config/--set): configs/train/retriever.yaml (the paper's) or configs/train/retriever_tiny.yaml.\n"
      "A killed run resumes from <out>/checkpoint. Data-parallel: ragruss launch --nproc N -- train-retriever ...\n"
      "Cross-fitting (ours): --set holdout_folds=K --set holdout_fold=F trains without fold F of the training\n"
      "subjects (sorted by name, the i-th in fold i mod K; <out>/holdout.json names them); icl --fold-retriever\n"
      "takes the K such folders.");
  cmd.run = [&cmd] {
    ragruss::rag::TrainRetrieverRequest r;
    r.dataset_dir = args.dataset;
    r.features_file = args.features;
    r.out_dir = cmd.common.out;
    r.workflow_file = args.workflow;
    for (const auto& [d, f] : args.extra.pairs()) r.extra.push_back({d, f});
    r.options = cmd.options<ragruss::rag::RetrieverTrainOptions>();
    cmd.override_seed(r.options.seed);
    ragruss::train::ProcessGroupOptions pg;
    pg.backend = ragruss::train::parse_backend(r.options.backend, "backend");
    ragruss::train::ProcessGroup group(ragruss::train::DistributedEnv::from_environment(), pg);
    const auto result = ragruss::rag::run_train_retriever(r, group);
    if (!group.env().is_main()) return;
    std::cout << "train-retriever: " << result.steps << " steps, final loss " << result.final_train_loss;
    if (!result.last_validation.is_null()) std::cout << ", validation " << result.last_validation.dump();
    std::cout << " -> " << r.out_dir.string() << "\n";
  };
}

const ragruss::app::Registration reg{
    "train-retriever", "train the ResMLP retriever (triplet loss) and build its context database", setup, 50};

}  // namespace
