// `ragruss pretrain-encoder`: the embedded default vision encoder (no CLIP weights available here).
#include <iostream>

#include "cli.h"
#include "ragruss/core/config.h"
#include "ragruss/core/manifest.h"
#include "ragruss/features/pretrain.h"

namespace {

struct Args {
  std::string dataset;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.app
      ->add_option("--dataset", args.dataset,
                   "dataset folder (frames.h5: training-subject frames; a.h5 too when window_weight > 0)")
      ->required()
      ->check(CLI::ExistingDirectory);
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
    ragruss::RunManifest manifest("pretrain-encoder", cmd.common.out, o.seed);
    manifest.write_config(ragruss::config::to_yaml(o));
    const auto r = ragruss::features::pretrain_encoder(args.dataset, cmd.common.out, o);
    manifest.add_input(std::filesystem::path(args.dataset) / "frames.h5");
    if (o.window_weight > 0) manifest.add_input(std::filesystem::path(args.dataset) / "a.h5");
    for (const auto& f : r.files) manifest.add_output(f);  // not the folder: it holds the runner's records too
    manifest.info() = {{"train_frames", r.train_frames},
                       {"train_windows", r.train_windows},
                       {"final_loss", r.final_loss},
                       {"final_window_loss", r.final_window_loss},
                       {"final_position_loss", r.final_position_loss},
                       {"final_shape_loss", r.final_shape_loss},
                       {"final_displacement_loss", r.final_displacement_loss},
                       {"linear_probe_train_accuracy", r.probe_train_accuracy},
                       {"linear_probe_test_accuracy", r.probe_test_accuracy},
                       {"window_probe_train_accuracy", r.window_probe_train_accuracy},
                       {"window_probe_test_accuracy", r.window_probe_test_accuracy},
                       {"seconds", r.seconds}};
    manifest.finish();
    std::cout << "pretrain-encoder: ";
    if (r.train_windows)
      std::cout << r.train_windows << " windows, final loss " << r.final_loss << " + window loss "
                << r.final_window_loss;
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
