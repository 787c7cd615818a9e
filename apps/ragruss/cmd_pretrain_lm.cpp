// `ragruss pretrain-lm`: the embedded default's SentencePiece vocabulary and small LLaMA.
#include <iostream>

#include "cli.h"
#include "ragruss/vlm/steps.h"
#include "vlm_common.h"

namespace {

struct Args {
  std::string dataset;
  std::int64_t stop_after = -1;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--dataset", args.dataset, "dataset folder (b_train.jsonl, c_train.jsonl, recipe.yaml)");
  cmd.app->add_option("--stop-after-steps", args.stop_after, "stop (with a checkpoint) after N steps, as a kill would")
      ->group("");
  cmd.add_out("output folder: a Hugging Face LLaMA folder (config.json, model.safetensors, tokenizer.model)");
  cmd.add_seed(0, "tokenizer sampling, weights, data order (overrides train.seed)");
  cmd.app->footer(
      "Options (--config/--set): configs/train/lm_tiny.yaml: tokenizer (vocab_size, ...), model (a LlamaConfig\n"
      "YAML, default configs/models/llm_tiny.yaml; vocab_size follows the tokenizer), train (lr, epochs, batch_size,\n"
      "...), max_sequences, max_tokens. A killed run resumes from <out>/checkpoint.");
  cmd.run = [&cmd] {
    ragruss::vlm::PretrainLmRequest r;
    r.dataset_dir = args.dataset;
    r.out_dir = cmd.common.out;
    r.options = cmd.options<ragruss::vlm::PretrainLmOptions>();
    cmd.override_seed(r.options.train.seed);
    r.stop_after_steps = args.stop_after;
    auto group = ragruss::app::make_group(r.options.train.backend);
    const auto s = ragruss::vlm::run_pretrain_lm(r, *group);
    if (!group->env().is_main()) return;
    std::cout << "pretrain-lm: vocabulary " << s.vocab_size << ", " << s.parameters << " parameters, " << s.train.steps
              << " steps, validation loss " << s.train.first_validation_loss << " -> " << s.train.last_validation_loss
              << ", " << static_cast<long>(s.train.to_json()["tokens_per_second"].get<double>()) << " tokens/s -> "
              << r.out_dir.string() << (s.train.complete ? "" : " (stopped early)") << "\n";
  };
}

const ragruss::app::Registration reg{
    "pretrain-lm", "train the embedded default's tokenizer and small LLaMA on the dataset text", setup, 62};

}  // namespace
