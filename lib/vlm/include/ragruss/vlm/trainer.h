#pragma once
// The training loop shared by pretrain-lm, pretrain-projector and finetune: AdamW, cosine decay with
// linear warm-up, gradient accumulation over micro-batches, gradient-norm clipping, held-out
// validation loss, metrics JSONL, progress with ETA, data parallelism over c10d (train::ProcessGroup),
// and one checkpoint (trainable parameters, optimizer, step; the data order and every random stream
// are functions of (seed, step)) from which a killed run resumes to the same weights.
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ragruss/core/config.h"

namespace ragruss::train {
class ProcessGroup;
}

namespace ragruss::vlm {

struct TrainOptions {
  double lr = 1e-5;               // AdamW peak learning rate, > 0
  double min_lr = 0.0;            // floor of the cosine decay, >= 0
  double weight_decay = 0.0;      // AdamW decoupled weight decay, >= 0
  double warmup_fraction = 0.03;  // of all steps, [0, 1)
  int epochs = 5;                 // passes over the (sub)sampled training set, >= 1
  int batch_size = 32;            // samples per optimiser step over all processes, >= 1
  int micro_batch_size = 4;       // samples per forward/backward (gradient accumulation), >= 1
  double clip_grad_norm = 1.0;    // max global gradient norm, 0 = no clipping
  // (ours) Training samples per epoch: 0 = all; n > 0 = n evenly spaced samples (a CPU budget).
  std::int64_t max_samples = 0;
  std::int64_t max_steps = 0;       // (ours) > 0: stop after that many optimiser steps (ends the schedule there)
  int validation_samples = 64;      // held-out samples for the validation loss, 0 = none
  int validate_every_steps = 0;     // 0 = at the end of each epoch
  int checkpoint_every_steps = 50;  // >= 1
  std::string backend = "auto";     // data-parallel c10d backend: auto | gloo | nccl
  std::uint64_t seed = 0;           // data order, dropout masks, LoRA initialisation
  template <class V>
  void fields(V& v) {
    v("lr", lr, config::positive());
    v("min_lr", min_lr, config::non_negative());
    v("weight_decay", weight_decay, config::non_negative());
    v("warmup_fraction", warmup_fraction, config::Range{0.0, 1.0, false, true});
    v("epochs", epochs, config::at_least(1));
    v("batch_size", batch_size, config::at_least(1));
    v("micro_batch_size", micro_batch_size, config::at_least(1));
    v("clip_grad_norm", clip_grad_norm, config::non_negative());
    v("max_samples", max_samples, config::at_least(0));
    v("max_steps", max_steps, config::at_least(0));
    v("validation_samples", validation_samples, config::at_least(0));
    v("validate_every_steps", validate_every_steps, config::at_least(0));
    v("checkpoint_every_steps", checkpoint_every_steps, config::at_least(1));
    v("backend", backend, config::one_of({"auto", "gloo", "nccl"}));
    v("seed", seed);
  }
};

// What a step trains.
struct TrainingProblem {
  std::string name;                          // "finetune", ... (progress, logs)
  std::vector<std::string> parameter_names;  // trainable tensors, in a fixed order
  std::vector<at::Tensor> parameters;        // requires_grad, same order
  std::int64_t train_samples = 0;            // indices 0..train_samples-1
  // Mean loss over the labelled tokens of the given training samples (a micro-batch), with autograd,
  // and the number of labelled tokens and of all tokens in it.
  std::function<at::Tensor(const std::vector<std::int64_t>& samples, std::int64_t& labelled, std::int64_t& tokens)>
      loss;
  // Mean loss on the held-out samples without autograd; empty = no validation.
  std::function<double()> validation_loss;
  std::function<void(std::uint64_t step_seed)> before_step;  // reseeds dropout streams; may be empty
  // Resolved options and data identity: a checkpoint written for another fingerprint is refused.
  std::string fingerprint;
};

struct TrainResult {
  std::int64_t steps = 0;
  double final_train_loss = 0.0;
  double first_validation_loss = -1.0;  // before training (-1 = none)
  double last_validation_loss = -1.0;
  bool resumed = false;
  double seconds = 0.0;                          // this process's training time
  std::int64_t tokens = 0;                       // tokens trained on (all ranks), the steps before a resume included
  std::int64_t samples = 0;                      // samples trained on (all ranks), the steps before a resume included
  std::int64_t tokens_now = 0, samples_now = 0;  // of those, this process's (for the rates)
  bool complete = false;                         // false when stopped by stop_after_steps
  nlohmann::json to_json() const;
};

// Trains into out_dir/checkpoint (resumed when present) and out_dir/metrics.jsonl. Only rank 0
// writes. stop_after_steps >= 0 stops (with a checkpoint) after that many total steps, as a kill would.
TrainResult run_training(const TrainOptions& options, TrainingProblem& problem, const std::filesystem::path& out_dir,
                         train::ProcessGroup& group, std::int64_t stop_after_steps = -1);

// The optimiser steps run_training takes for `samples` training samples.
std::int64_t planned_steps(const TrainOptions& options, std::int64_t samples);

// Evenly spaced subset of 0..n-1 of size min(n, max) (max 0 = all), in order.
std::vector<std::int64_t> even_subset(std::int64_t n, std::int64_t max);

// A subset of 0..labels.size()-1 of size min(n, max) (max 0 = all), in order, stratified by label:
// every label first gets min(its count, min_per_label) rows, the rest of the budget is shared in
// proportion to the rows each label has left (largest remainders, ties to the smaller label), and
// each label's rows are evenly spaced within it. Throws when min_per_label over all labels exceeds max.
std::vector<std::int64_t> stratified_subset(const std::vector<int>& labels, std::int64_t max,
                                            std::int64_t min_per_label = 0);

}  // namespace ragruss::vlm
