// `ragruss icl`: fills dataset C's contexts with the retriever's top-k.
#include <iostream>

#include "cli.h"
#include "ragruss/vlm/steps.h"

namespace {

struct Args {
  std::string dataset, retriever, features, workflow;
  std::vector<std::string> fold_retrievers;
  int k = 0;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--dataset", args.dataset, "dataset folder (a.h5, c_train.jsonl, c_test.jsonl, recipe.yaml)");
  cmd.add_input_dir("--retriever", args.retriever, "train-retriever output folder (weights and database/)");
  cmd.add_input_file("--features", args.features, "features.h5 the retriever was trained on");
  cmd.app
      ->add_option("--fold-retriever", args.fold_retrievers,
                   "(ours, repeatable) cross-fitting: train-retriever outputs with holdout_folds = K, one per fold; "
                   "each training sample's contexts come from the one that held out its subject")
      ->check(CLI::ExistingDirectory);
  cmd.add_workflow(args.workflow, "the dataset recipe's");
  cmd.app->add_option("--k", args.k, "contexts per sample (overrides the config's k; default 2)");
  cmd.add_out("output folder: c_train.jsonl, c_test.jsonl with contexts, recipe.yaml, icl.json");
  cmd.add_seed(0, "the per-sample k, lag and lead draws (overrides the config's seed)");
  cmd.app->footer(
      "Options (--config/--set): k (contexts stored per sample), train_k_mix (the k each training sample trains\n"
      "with, e.g. [0, 1, 2], so one fine-tuned model serves every ablation), train_previous_lag and\n"
      "train_previous_lead (ours: the share of training samples staying in a stage whose previous stage is\n"
      "moved one stage back, or forward, as a closed loop's own lagging or premature answer names it; their\n"
      "answers stay the truth), distinct_subjects (ours: the k contexts from k different subjects), seed.\n"
      "Contexts come from the retriever's database entries of this dataset's training split, never from the\n"
      "sample's own subject. With --fold-retriever (cross-fitting), a training sample's contexts come from the\n"
      "fold retriever that never saw its subject, so that training contexts are as often wrong as a test\n"
      "query's; e.g. for K = 4: train-retriever --set holdout_folds=4 --set holdout_fold=F (F = 0..3).");
  cmd.run = [&cmd] {
    ragruss::vlm::IclRequest r;
    r.dataset_dir = args.dataset;
    r.retriever_dir = args.retriever;
    r.features_file = args.features;
    r.workflow_file = args.workflow;
    for (const auto& d : args.fold_retrievers) r.fold_retriever_dirs.emplace_back(d);
    r.out_dir = cmd.common.out;
    r.options = cmd.options<ragruss::vlm::IclOptions>();
    if (cmd.app->count("--k")) r.options.k = args.k;
    cmd.override_seed(r.options.seed);
    const auto s = ragruss::vlm::run_icl(r);
    std::cout << "icl: " << s.train_samples << " training + " << s.test_samples << " test samples, " << r.options.k
              << " contexts each from " << s.database_size
              << " entries (top-1 of the sample's stage: " << s.top1_stage_match << ") -> " << r.out_dir.string()
              << "\n";
  };
}

const ragruss::app::Registration reg{"icl", "fill dataset C with retrieved in-context examples (top-k, other subjects)",
                                     setup, 60};

}  // namespace
