#pragma once
// `ragruss pretrain-encoder`: the embedded default vision encoder when no CLIP weights are given.
// A small CLIP ViT (configs/models/tiny.yaml) is trained on the training-subject frames of a dataset
// (dataset B's images) with a contrastive objective between each image's feature token (CLS of the
// hidden state the pipeline uses, through a projection head) and learned embeddings of the answer
// texts (one per stage): InfoNCE, image -> text, temperature tau. It is written as a Hugging Face
// folder (config.json, model.safetensors with `vision_model.` keys, preprocessor_config.json) that
// every --encoder option accepts; downstream it is frozen like PubMedCLIP.
#include <cstdint>
#include <filesystem>
#include <string>

#include "ragruss/core/config.h"

namespace ragruss::features {

struct PretrainEncoderOptions {
  std::string architecture = "configs/models/tiny.yaml";  // VisionConfig YAML (shipped path or file)
  int layer = -2;                 // hidden state whose CLS is trained (the one features use)
  int epochs = 3;                 // passes over the sampled training frames, >= 1
  int max_frames = 3000;          // training frames sampled per run (0 = all), >= 0
  bool balance_stages = true;     // sample max_frames evenly over stages (rare stages fully kept)
  int batch_size = 64;            // >= 2
  double lr = 5e-4;               // AdamW peak, > 0
  double weight_decay = 0.05;     // >= 0
  double warmup_fraction = 0.1;   // [0, 1)
  int projection_dim = 128;       // contrastive embedding width, >= 2
  double temperature = 0.07;      // InfoNCE temperature, > 0
  // Augmentation of training images (uint8, before preprocessing), drawn per (epoch, frame) from the
  // seed: mirror left-right (a left neck seen as a right one; stage cues are symmetric), shift by up
  // to augment_shift_px in each direction (zero fill, as outside the volume), gain x U(1 - g, 1 + g).
  bool augment_flip = true;       // random left-right mirror
  int augment_shift_px = 16;      // max |shift| per axis in pixels, [0, 112]
  double augment_gain = 0.2;      // g in [0, 1)
  int probe_frames = 3000;        // frames per split for the linear probe (0 = all), >= 0
  int probe_steps = 300;          // full-batch optimiser steps of the linear probe, >= 1
  std::uint64_t seed = 0;         // weights, frame sampling, batch order
  template <class V>
  void fields(V& v) {
    v("architecture", architecture);
    v("layer", layer);
    v("epochs", epochs, config::between(1, 100000));
    v("max_frames", max_frames, config::non_negative());
    v("balance_stages", balance_stages);
    v("batch_size", batch_size, config::between(2, 1 << 16));
    v("lr", lr, config::positive());
    v("weight_decay", weight_decay, config::non_negative());
    v("warmup_fraction", warmup_fraction, config::Range{0.0, 1.0, false, true});
    v("projection_dim", projection_dim, config::between(2, 1 << 16));
    v("temperature", temperature, config::positive());
    v("augment_flip", augment_flip);
    v("augment_shift_px", augment_shift_px, config::between(0, 112));
    v("augment_gain", augment_gain, config::Range{0.0, 1.0, false, true});
    v("probe_frames", probe_frames, config::non_negative());
    v("probe_steps", probe_steps, config::between(1, 1 << 20));
    v("seed", seed);
  }
};

struct PretrainEncoderResult {
  std::int64_t train_frames = 0;
  double final_loss = 0.0;
  double probe_train_accuracy = 0.0;  // linear probe on the feature token, training subjects
  double probe_test_accuracy = 0.0;   // the same probe on test subjects
  double seconds = 0.0;
};

// dataset_dir holds frames.h5 (frame store with `split` and `stage`). Writes the encoder folder.
PretrainEncoderResult pretrain_encoder(const std::filesystem::path& dataset_dir, const std::filesystem::path& out_dir,
                                       const PretrainEncoderOptions& options);

}  // namespace ragruss::features
