#pragma once
// `ragruss pretrain-encoder`: the embedded default vision encoder when no CLIP weights are given.
// A small CLIP ViT (configs/models/tiny.yaml) is trained on the training-subject frames of a dataset
// (dataset B's images) with a contrastive objective between each image's feature token (CLS of the
// hidden state the pipeline uses, through a projection head) and learned embeddings of the answer
// texts (one per stage): InfoNCE, image -> text, temperature tau. With window_weight > 0 it trains on
// dataset A's windows instead (a.h5, training split): both frames of each window take the InfoNCE
// term, and a small head on [h(I_t), h(I_t-D), one-hot previous stage] -> stage adds a cross-entropy
// term, so the feature token learns what the retriever must tell apart from two frames: which way
// the probe moves (Transverse scan completed vs Return to carotid bulb look alike) and where a lumen
// splits or converges. The heads are dropped afterwards. It is written as a Hugging Face
// folder (config.json, model.safetensors with `vision_model.` keys, preprocessor_config.json) that
// every --encoder option accepts; downstream it is frozen like PubMedCLIP.
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "ragruss/core/config.h"
#include "ragruss/core/rng.h"

namespace ragruss::features {

struct PretrainEncoderOptions {
  std::string architecture = "configs/models/tiny.yaml";  // VisionConfig YAML (shipped path or file)
  std::string init;  // encoder folder to start from (its architecture wins); "" = random
  // With init: train it at this patch size instead of its own (0 = its own). The patch embedding is
  // resized and the position embeddings interpolated to the new grid (vision::load_resized_patch_grid),
  // so a finer grid starts from the coarse encoder rather than from random weights.
  int init_patch_size = 0;
  int layer = -2;                // hidden state whose CLS is trained (the one features use)
  int epochs = 3;                // passes over the sampled training frames, >= 1
  int max_frames = 3000;         // training frames sampled per run (0 = all), >= 0
  bool balance_stages = true;    // sample max_frames evenly over stages (rare stages fully kept)
  int batch_size = 64;           // >= 2
  double lr = 5e-4;              // AdamW peak, > 0
  double weight_decay = 0.05;    // >= 0
  double warmup_fraction = 0.1;  // [0, 1)
  int projection_dim = 128;      // contrastive embedding width, >= 2
  double window_weight = 0.0;    // weight of the window stage term; 0 = frames only (no a.h5 needed)
  int max_windows = 4000;        // training windows sampled per run when window_weight > 0 (0 = all)
  int window_hidden = 256;       // width of the window head's hidden layer, >= 1
  // Weight of the boundary-offset term: linear heads on the feature token regress, per stage
  // boundary crossed within a translating phase (forward 1|2, 2|3, 3|4; return 5|6 on the carotid),
  // where the frame lies along the scan relative to its subject's crossing of that boundary, in
  // units of position_scale_mm, clipped to [-1, 1] (smooth L1), and classify which side of it the
  // frame is on (logistic). 0 = off.
  double position_weight = 0.0;
  double position_scale_mm = 8.0;  // > 0
  double position_beta = 0.1;      // the offset's smooth-L1 beta, in units of position_scale_mm, > 0
  // Window objective only: weight of the displacement term, a linear map of h(I_t) - h(I_t-D)
  // regressing the probe's move along the scan between the two frames (recorded positions, in
  // units of position_scale_mm, clipped to [-1, 1]; translating phases only). 0 = off.
  double displacement_weight = 0.0;
  double displacement_beta = 0.05;  // its smooth-L1 beta, in units of position_scale_mm, > 0
  // Weight of the lumen-shape term: a linear head on the feature token regresses the lumen's shape
  // in the frame's label slice as the demonstrations recorded it (frames.h5 lumen_elongation and
  // lumen_gap_mm): [log2 elongation, gap / 2 mm] / shape_scale, each clipped to [0, 1] (smooth L1), on
  // translating-phase frames that show lumen. The stage rules of the bifurcation are shape rules
  // (stage 4: divided lumens; stage 6: converged ones), the same for every subject. 0 = off.
  double shape_weight = 0.0;
  double shape_scale = 1.0;  // > 0; 0.5 spends the target's range on elongations up to 1.41 and gaps up to 1 mm
  double shape_beta = 0.05;  // its smooth-L1 beta, in units of shape_scale, > 0
  // Window objective only (ours): weight of the dilation term, a linear map of h(I_t) - h(I_t-D)
  // regressing how the lumen's area changed between the two frames (frames.h5 lumen_area_mm2):
  // log2(area(I_t) / area(I_t-D)) / dilation_scale, clipped to [-1, 1] (smooth L1), on windows whose
  // two frames are in a translating phase and show lumen. The bulb's onset is a dilation of a few
  // percent relative to the examination's own CCA, which neither a frame alone nor the other terms
  // ask the features to see. 0 = off.
  double dilation_weight = 0.0;
  double dilation_scale = 0.5;  // > 0; 0.5: area ratios up to 1.41 span the target's range
  double dilation_beta = 0.05;  // its smooth-L1 beta, in units of dilation_scale, > 0
  double temperature = 0.07;    // InfoNCE temperature, > 0
  double text_init_std = 0.02;  // standard deviation of the stage-text embeddings' random start, > 0
  // Augmentation of training images (uint8, before preprocessing), drawn per (epoch, frame) from the
  // seed: mirror left-right (a left neck seen as a right one; stage cues are symmetric), shift by up
  // to augment_shift_px in each direction (zero fill, as outside the volume), gain x U(1 - g, 1 + g).
  bool augment_flip = true;   // random left-right mirror
  int augment_shift_px = 16;  // max |shift| per axis in pixels, [0, 112]
  double augment_gain = 0.2;  // g in [0, 1)
  // Zoom the anatomy by U(1 - z, 1 + z) about the footprint centre (bilinear), so that lumen size and
  // depth stop standing in for position along the vessel (the bulb dilates the lumen near the
  // bifurcation by a subject-specific amount). 0 = off.
  double augment_scale = 0.0;  // z in [0, 0.5)
  // A brightness ramp with depth, U(-r, r) grey levels from the skin to the bottom row (centred),
  // added to echoes (not to black): the residual attenuation after TGC differs between subjects
  // (about 9 dB, some 40 grey levels at the bottom row, over the phantom's attenuation range). 0 = off.
  double augment_depth_gain = 0.0;  // r in [0, 255]
  int probe_frames = 3000;          // frames (windows) per split for the linear probes (0 = all), >= 0
  int probe_steps = 300;            // full-batch optimiser steps of the linear probe, >= 1
  std::uint64_t seed = 0;           // weights, frame sampling, batch order
  template <class V>
  void fields(V& v) {
    v("architecture", architecture);
    v("init", init);
    v("init_patch_size", init_patch_size, config::non_negative());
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
    v("text_init_std", text_init_std, config::positive());
    v("window_weight", window_weight, config::non_negative());
    v("max_windows", max_windows, config::non_negative());
    v("window_hidden", window_hidden, config::between(1, 1 << 16));
    v("position_weight", position_weight, config::non_negative());
    v("position_scale_mm", position_scale_mm, config::positive());
    v("position_beta", position_beta, config::positive());
    v("displacement_weight", displacement_weight, config::non_negative());
    v("displacement_beta", displacement_beta, config::positive());
    v("shape_weight", shape_weight, config::non_negative());
    v("shape_scale", shape_scale, config::positive());
    v("shape_beta", shape_beta, config::positive());
    v("dilation_weight", dilation_weight, config::non_negative());
    v("dilation_scale", dilation_scale, config::positive());
    v("dilation_beta", dilation_beta, config::positive());
    v("augment_flip", augment_flip);
    v("augment_shift_px", augment_shift_px, config::between(0, 112));
    v("augment_gain", augment_gain, config::Range{0.0, 1.0, false, true});
    v("augment_scale", augment_scale, config::Range{0.0, 0.5, false, true});
    v("augment_depth_gain", augment_depth_gain, config::Range{0.0, 255.0});
    v("probe_frames", probe_frames, config::non_negative());
    v("probe_steps", probe_steps, config::between(1, 1 << 20));
    v("seed", seed);
  }
};

struct PretrainEncoderResult {
  std::int64_t train_frames = 0;   // frame objective: frames sampled
  std::int64_t train_windows = 0;  // window objective: windows sampled (two frames each)
  double final_loss = 0.0;         // InfoNCE, last epoch's mean
  // Last epoch's mean of each objective that was on, by name: "window" (window cross-entropy),
  // "position" (boundary-offset smooth L1 + side logistic), "displacement" (window displacement
  // smooth L1), "shape" (lumen-shape smooth L1), "dilation" (window dilation smooth L1).
  std::map<std::string, double> final_objective_loss;
  double final_loss_of(const std::string& objective) const {  // 0 when it was off
    const auto it = final_objective_loss.find(objective);
    return it == final_objective_loss.end() ? 0.0 : it->second;
  }
  double probe_train_accuracy = 0.0;  // linear probe on the feature token, training subjects
  double probe_test_accuracy = 0.0;   // the same probe on test subjects
  // Window objective only: a linear probe on [h(I_t), h(I_t-D), one-hot previous stage] -> stage,
  // fit on training windows; on test windows its accuracy averaged over stages (as Top@1's average).
  double window_probe_train_accuracy = 0.0;
  double window_probe_test_accuracy = 0.0;
  double seconds = 0.0;
  std::vector<std::filesystem::path> files;  // the encoder folder's files written (the manifest's outputs)
};

// The boundary-offset targets (position_weight > 0), computed from what the demonstrations recorded
// per frame (no annotation needed). For stage boundary k (0-based: between stages k + 1 and k + 2),
// a subject's crossing is the mean, over its scans, of the midpoint between the last frame of the
// earlier stage and the next step's frame of the later stage, both in the same translating phase
// (0 forward or 1 return) of one scan. Every translating-phase frame of a subject with that crossing
// gets offset (position - crossing) / scale_mm clipped to [-1, 1] and mask 1; other entries are 0.
// Position along the scan is world z (DESIGN section 2: the transverse scans run along it).
struct FrameTrack {
  std::vector<std::int32_t> stage, phase, subject, scan, step;  // per frame, as frames.h5 stores them
  std::vector<double> position_mm;                              // per frame, along the scan
};
struct BoundaryOffsets {
  int boundaries = 0;               // stages - 1 (at least 1)
  std::vector<float> offset, mask;  // frames x boundaries, row-major
};
BoundaryOffsets boundary_offsets(const FrameTrack& track, int stages, double scale_mm);

// One training image (h x w uint8, row-major), augmented in place as `options` ask (augment_flip,
// augment_shift_px, augment_gain, augment_scale), drawn from `rng`.
void augment_frame(std::uint8_t* image, std::int64_t h, std::int64_t w, const PretrainEncoderOptions& options, Rng rng);

// dataset_dir holds frames.h5 (frame store with `split` and `stage`) and, for the window objective,
// a.h5. Writes the encoder folder.
PretrainEncoderResult pretrain_encoder(const std::filesystem::path& dataset_dir, const std::filesystem::path& out_dir,
                                       const PretrainEncoderOptions& options);

struct PretrainEncoderRequest {
  std::filesystem::path dataset_dir, out_dir;
  PretrainEncoderOptions options;
};
// The `pretrain-encoder` step: pretrain_encoder with out_dir's config.yaml first and manifest.json
// last (its outputs: the encoder folder's files, not the folder, which holds a runner's records too).
PretrainEncoderResult run_pretrain_encoder(const PretrainEncoderRequest& request);

}  // namespace ragruss::features
