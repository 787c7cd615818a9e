// `ragruss train-retriever`: ResMLP with triplet loss over dataset A and cached features.
#include <algorithm>
#include <iostream>
#include <memory>

#include "cli.h"
#include "ragruss/core/config.h"
#include "ragruss/core/manifest.h"
#include "ragruss/rag/pipeline.h"
#include "ragruss/train/distributed.h"

namespace {

struct Args {
  std::string dataset, features, workflow;
  ragruss::app::ExtraTrainingArgs extra;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.app->add_option("--dataset", args.dataset, "dataset folder (a.h5, frames.h5)")
      ->required()
      ->check(CLI::ExistingDirectory);
  cmd.app->add_option("--features", args.features, "features.h5 from ragruss features")
      ->required()
      ->check(CLI::ExistingFile);
  cmd.add_workflow(args.workflow);
  args.extra.add_to(cmd.app);
  cmd.add_out("output folder: retriever.safetensors, retriever.yaml, database/, metrics.jsonl, checkpoint/");
  cmd.add_seed(0, "batch order, triplet choice, initial weights (overrides the config's seed)");
  cmd.app->footer(
      "Options (--config/--set): configs/train/retriever.yaml (the paper's) or configs/train/retriever_tiny.yaml.\n"
      "A killed run resumes from <out>/checkpoint. Data-parallel: ragruss launch --nproc N -- train-retriever ...");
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
    const bool main_rank = group.env().is_main();
    std::unique_ptr<ragruss::RunManifest> manifest;
    if (main_rank) {
      manifest = std::make_unique<ragruss::RunManifest>("train-retriever", r.out_dir, r.options.seed);
      manifest->write_config(ragruss::config::to_yaml(r.options));
    }
    const auto result = ragruss::rag::run_train_retriever(r, group);
    if (!main_rank) return;
    manifest->add_input(std::filesystem::path(args.dataset) / "a.h5");
    manifest->add_input(args.features);
    args.extra.add_inputs(*manifest);
    manifest->add_output(r.out_dir / ragruss::rag::kRetrieverWeightsFile);
    manifest->add_output(r.out_dir / ragruss::rag::kRetrieverOptionsFile);
    manifest->add_output(r.out_dir / "database");
    manifest->info() = {{"steps", result.steps},
                        {"final_train_loss", result.final_train_loss},
                        {"last_validation", result.last_validation},
                        {"resumed", result.resumed},
                        {"world_size", group.env().world_size}};
    manifest->finish();
    std::cout << "train-retriever: " << result.steps << " steps, final loss " << result.final_train_loss;
    if (!result.last_validation.is_null()) std::cout << ", validation " << result.last_validation.dump();
    std::cout << " -> " << r.out_dir.string() << "\n";
  };
}

const ragruss::app::Registration reg{
    "train-retriever", "train the ResMLP retriever (triplet loss) and build its context database", setup, 50};

}  // namespace
