// `ragruss eval-answers`: open-loop answers on the test subjects' dataset-C windows.
#include <iostream>
#include <sstream>

#include "cli.h"
#include "ragruss/core/error.h"
#include "ragruss/vlm/steps.h"

namespace {

struct Args {
  std::string model, dataset, features, workflow, k;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--model", args.model, "finetune (or pretrain-projector) model folder");
  cmd.add_input_dir("--dataset", args.dataset, "icl output folder (c_test.jsonl with contexts)");
  cmd.add_input_file("--features", args.features, "features.h5 of the dataset's frames");
  cmd.add_workflow(args.workflow, "the dataset recipe's");
  cmd.app->add_option("--k", args.k, "context counts to evaluate, comma-separated (default 0,1,2)");
  cmd.add_out("output folder: answers.json, answers.md, generations.jsonl");
  cmd.app->footer(
      "Options (--config/--set): k, max_samples (test samples answered, 0 = all), sampling (even | per_stage:\n"
      "max_samples / stages from each stage), decodings (free, constrained, consistent), max_new_tokens, llm.\n"
      "answers.md has per k and decoding the stage, explanation and next-API accuracy (macro over stages, and\n"
      "per stage), and for k >= 1 the answers against the top-1 retrieved context: how often the stage answer\n"
      "is that context's, and how often it is right when the context is right and when it is wrong. Where the\n"
      "dataset's recipe sets label_delay_steps, also the accuracy without the test windows on a delayed stage's\n"
      "first frame (the model was trained to answer the stage before there; the rules score it wrong).");
  cmd.run = [&cmd] {
    ragruss::vlm::EvalAnswersRequest r;
    r.model_dir = args.model;
    r.dataset_dir = args.dataset;
    r.features_file = args.features;
    r.workflow_file = args.workflow;
    r.out_dir = cmd.common.out;
    r.options = cmd.options<ragruss::vlm::EvalAnswersOptions>();
    if (!args.k.empty()) {
      r.options.k.clear();
      std::stringstream ss(args.k);
      std::string item;
      while (std::getline(ss, item, ',')) {
        std::size_t used = 0;
        int v = -1;
        try {
          v = std::stoi(item, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        RAGRUSS_CHECK(used == item.size() && v >= 0,
                      "--k: \"" << item << "\" is not a context count (expected e.g. 0,1,2)");
        r.options.k.push_back(v);
      }
    }
    const auto result = ragruss::vlm::run_eval_answers(r);
    for (const auto& [k, block] : result["k"].items())
      std::cout << "eval-answers: k = " << k << ": stage " << block["average"]["stage"].get<double>() << ", next API "
                << block["average"]["next_api"].get<double>() << ", invalid "
                << block["average"]["invalid"].get<double>() << "\n";
    std::cout << "-> " << r.out_dir.string() << "/answers.md\n";
  };
}

const ragruss::app::Registration reg{"eval-answers",
                                     "open-loop stage / explanation / next-API accuracy on test windows", setup, 68};

}  // namespace
