// `ragruss finetune`: dataset C with retrieved contexts, projector + LoRA.
#include <iostream>

#include "cli.h"
#include "ragruss/vlm/steps.h"
#include "vlm_common.h"

namespace {

struct Args {
  std::string dataset, features, init, llm;
  std::int64_t stop_after = -1;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--dataset", args.dataset, "icl output folder (c_train.jsonl, c_test.jsonl with contexts)");
  cmd.add_input_file("--features", args.features, "features.h5 of the dataset's frames");
  cmd.app->add_option("--init", args.init, "pretrain-projector model folder (its LLM, projector and prompt layout)")
      ->check(CLI::ExistingDirectory);
  cmd.app->add_option("--llm", args.llm, "LLaMA folder (without --init, or to replace its LLM)")
      ->check(CLI::ExistingDirectory);
  cmd.app->add_option("--stop-after-steps", args.stop_after, "stop (with a checkpoint) after N steps")->group("");
  cmd.add_out("model folder: vlm.yaml, projector.safetensors, adapter/ (PEFT), metrics.jsonl, checkpoint/");
  cmd.add_seed(0, "LoRA initialisation, dropout and data order (overrides train.seed)");
  cmd.app->footer(
      "Options (--config/--set): configs/train/finetune.yaml (the paper's schedule) or finetune_tiny.yaml: lora\n"
      "(r, alpha, dropout, target_modules), train (lr, epochs, batch_size, micro_batch_size, clip_grad_norm, ...).\n"
      "With train.max_samples, sampling: even (every n-th window) or stratified (each stage's share exactly;\n"
      "min_per_stage N: at least N windows of every stage), e.g. --set sampling=stratified.\n"
      "keep_first_queries: true keeps every sample without a previous stage (the closed loop's first query;\n"
      "a dataset made with start_windows: true) and draws the rest of max_samples from the others.\n"
      "Each sample trains with its own k contexts (ragruss icl's train_k_mix). A killed run resumes from\n"
      "<out>/checkpoint to the same weights. Data-parallel: ragruss launch --nproc N -- finetune ...");
  cmd.run = [&cmd] {
    ragruss::vlm::FinetuneRequest r;
    r.dataset_dir = args.dataset;
    r.features_file = args.features;
    r.init_dir = args.init;
    r.llm_dir = args.llm;
    r.out_dir = cmd.common.out;
    r.options = cmd.options<ragruss::vlm::FinetuneOptions>();
    cmd.override_seed(r.options.train.seed);
    r.stop_after_steps = args.stop_after;
    auto group = ragruss::app::make_group(r.options.train.backend);
    const auto s = ragruss::vlm::run_finetune(r, *group);
    if (!group->env().is_main()) return;
    std::cout << "finetune: " << s.trainable_parameters << " trainable parameters, " << s.train.steps
              << " steps, validation loss " << s.train.first_validation_loss << " -> " << s.train.last_validation_loss
              << " -> " << r.out_dir.string() << (s.train.complete ? "" : " (stopped early)") << "\n";
  };
}

const ragruss::app::Registration reg{
    "finetune", "instruction-tune projector + LoRA on dataset C with retrieved contexts", setup, 66};

}  // namespace
