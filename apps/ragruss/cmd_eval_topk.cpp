// `ragruss eval-topk`: the paper's retrieval table (Top@k per stage, test subjects vs training database).
#include <iostream>

#include "cli.h"
#include "ragruss/rag/steps.h"

namespace {

struct Args {
  std::string retriever, dataset, features, workflow;
  int k = 2;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--retriever", args.retriever, "train-retriever output folder");
  cmd.add_input_dir("--dataset", args.dataset, "dataset folder (a.h5: its test split gives the queries)");
  cmd.add_input_file("--features", args.features, "features.h5 of that dataset");
  cmd.add_top_k(args.k);
  cmd.add_workflow(args.workflow);
  cmd.add_out(
      "output folder: topk.md, topk.json (per stage and per test subject), confusion.csv, queries.csv (every query "
      "and what it retrieved)");
  cmd.reads_options = false;  // every input is a flag
  cmd.run = [&cmd] {
    ragruss::rag::EvalTopkRequest r{args.retriever, args.dataset, args.features, cmd.common.out, args.k, args.workflow};
    const auto report = ragruss::rag::run_eval_topk(r);
    std::cout << report.to_markdown("Retrieval Top@k");
  };
}

const ragruss::app::Registration reg{"eval-topk", "retrieval Top@k per stage on test subjects (the paper's table)",
                                     setup, 55};

}  // namespace
