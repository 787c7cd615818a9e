// `ragruss pretrain-projector`: dataset B, LLM frozen, projector only.
#include <iostream>

#include "cli.h"
#include "ragruss/vlm/steps.h"
#include "vlm_common.h"

namespace {

struct Args {
  std::string dataset, features, llm;
  std::int64_t stop_after = -1;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--dataset", args.dataset, "dataset folder (b_train.jsonl, b_test.jsonl)");
  cmd.add_input_file("--features", args.features, "features.h5 of the dataset's frames");
  cmd.add_input_dir("--llm", args.llm,
                    "Hugging Face LLaMA folder with tokenizer.model (pretrain-lm's output, or Vicuna)");
  cmd.app->add_option("--stop-after-steps", args.stop_after, "stop (with a checkpoint) after N steps")->group("");
  cmd.add_out("model folder: vlm.yaml, projector.safetensors, metrics.jsonl, checkpoint/");
  cmd.add_seed(0, "projector initialisation and data order (overrides train.seed)");
  cmd.app->footer(
      "Options (--config/--set): configs/train/projector.yaml (the paper's: 5 epochs, batch 32, lr 1e-5, cosine,\n"
      "3 % warm-up) or configs/train/projector_tiny.yaml. projector.type: paper (GELU after both layers) or\n"
      "mlp2x_gelu (LLaVA). A killed run resumes from <out>/checkpoint.");
  cmd.run = [&cmd] {
    ragruss::vlm::PretrainProjectorRequest r;
    r.dataset_dir = args.dataset;
    r.features_file = args.features;
    r.llm_dir = args.llm;
    r.out_dir = cmd.common.out;
    r.options = cmd.options<ragruss::vlm::ProjectorTrainOptions>();
    cmd.override_seed(r.options.train.seed);
    r.stop_after_steps = args.stop_after;
    auto group = ragruss::app::make_group(r.options.train.backend);
    const auto s = ragruss::vlm::run_pretrain_projector(r, *group);
    if (!group->env().is_main()) return;
    std::cout << "pretrain-projector: " << s.trainable_parameters << " trainable parameters, " << s.train.steps
              << " steps, validation loss " << s.train.first_validation_loss << " -> " << s.train.last_validation_loss
              << " -> " << r.out_dir.string() << (s.train.complete ? "" : " (stopped early)") << "\n";
  };
}

const ragruss::app::Registration reg{"pretrain-projector", "align the projector on dataset B (LLM and encoder frozen)",
                                     setup, 64};

}  // namespace
