// `ragruss export`: the deployable bundle.
#include <iostream>

#include "cli.h"
#include "ragruss/bundle/bundle.h"

namespace {

struct Args {
  std::string encoder, features, retriever, model, dataset;
  std::string llm = "merged";
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.app->add_option("--encoder", args.encoder, "vision encoder folder (Hugging Face CLIP vision tower)")->required();
  cmd.app
      ->add_option("--features", args.features, "the dataset's features.h5 (its config.yaml gives the encoder options)")
      ->required();
  cmd.app->add_option("--retriever", args.retriever, "train-retriever output folder")->required();
  cmd.app->add_option("--model", args.model, "finetune output folder (vlm.yaml, projector, adapter)")->required();
  cmd.app->add_option("--dataset", args.dataset, "the dataset or icl folder (c_train.jsonl: the contexts' answers)")
      ->required();
  cmd.app
      ->add_option("--llm", args.llm,
                   "merged: the LLM with LoRA merged, copied; adapter: the PEFT adapter, the base LLM referenced by "
                   "path + SHA-256 (7B bases)")
      ->check(CLI::IsMember({"merged", "adapter"}))
      ->capture_default_str();
  cmd.add_out("bundle folder (written beside as <out>.partial and renamed when complete)");
  cmd.app->footer(
      "The bundle holds the workflow, encoder, retriever and its database (the training split's entries with their\n"
      "frames' patch tokens), projector (also as LLaVA's mm_projector.bin), the LLM with LoRA merged (or with\n"
      "--llm adapter the PEFT adapter and the base LLM's path and file hashes), and bundle.json with the SHA-256\n"
      "and size of every file; ask, ask --serve and evaluate --bundle verify it first.");
  cmd.reads_options = false;  // every input is a flag
  cmd.run = [&cmd] {
    ragruss::bundle::ExportRequest r;
    r.encoder_dir = args.encoder;
    r.features_file = args.features;
    r.retriever_dir = args.retriever;
    r.model_dir = args.model;
    r.dataset_dir = args.dataset;
    r.out_dir = cmd.common.out;
    r.options.llm = args.llm;
    const auto s = ragruss::bundle::run_export(r);
    std::cout << "export: " << s.files << " files, " << s.bytes / 1000000.0 << " MB, " << s.contexts << " contexts -> "
              << r.out_dir.string() << "\n";
  };
}

const ragruss::app::Registration reg{"export", "write a verified, self-contained bundle for ask / evaluate / a robot",
                                     setup, 80};

}  // namespace
