// `ragruss pretrain-encoder`: the embedded default vision encoder (no CLIP weights available here).
#include <iostream>

#include "cli.h"
#include "ragruss/features/encoder_training.h"

namespace {

struct Args {
  std::string dataset;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--dataset", args.dataset,
                    "dataset folder (frames.h5: training-subject frames; a.h5 too when window_weight > 0)");
  cmd.add_out("encoder folder to write (Hugging Face layout: config.json, model.safetensors)");
  cmd.add_seed(0, "weights, frame sampling and batch order (overrides the config's seed)");
  cmd.app->footer(
      "Options (--config/--set): configs/train/encoder.yaml. window_weight > 0 trains on a.h5's windows\n"
      "(stage of [I_t, I_t-D, previous stage]), position_weight on each frame's offset from its subject's\n"
      "stage boundaries, displacement_weight on the probe's move between the two frames, shape_weight\n"
      "on the lumen's shape in the frame (frames.h5 lumen_elongation, lumen_gap_mm); init=DIR\n"
      "fine-tunes an existing encoder folder, and init_patch_size=P retrains it on a P px patch grid (its patch\n"
      "embedding resized, its position embeddings interpolated). experiments/encoder_tiny.yaml runs it on its own\n"
      "synthetic cohort; make demo starts from its shipped result, models/encoder_tiny.");
  cmd.run = [&cmd] {
    auto o = cmd.options<ragruss::features::PretrainEncoderOptions>();
    cmd.override_seed(o.seed);
    const auto r = ragruss::features::run_pretrain_encoder({args.dataset, cmd.common.out, o});
    std::cout << "pretrain-encoder: ";
    if (r.train_windows)
      std::cout << r.train_windows << " windows, final loss " << r.final_loss << " + window loss "
                << r.final_loss_of("window");
    else
      std::cout << r.train_frames << " frames, final loss " << r.final_loss;
    std::cout << "; linear-probe stage accuracy train " << r.probe_train_accuracy << ", test subjects "
              << r.probe_test_accuracy;
    if (r.train_windows)
      std::cout << "; window probe on test subjects (mean over stages) " << r.window_probe_test_accuracy;
    std::cout << " -> " << cmd.common.out << "\n";
  };
}

const ragruss::app::Registration reg{
    "pretrain-encoder", "train the embedded default ViT encoder on a dataset's frames or dataset A windows", setup, 35};

}  // namespace
