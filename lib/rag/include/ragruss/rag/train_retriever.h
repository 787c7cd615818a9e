#pragma once
// Retriever training (DESIGN 7): AdamW, cosine decay with warm-up, triplet loss over the dataset's
// sampled triplets (optionally mined within the batch), validation on held-out subjects every epoch,
// metrics as JSONL, checkpoints every N steps and at the end, exact resume, data-parallel over c10d.
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ragruss/rag/retriever.h"

namespace ragruss::train {
class ProcessGroup;
}

namespace ragruss::rag {

struct RetrieverTrainOptions {
  ResMlpOptions model;
  double lr = 3e-6;              // AdamW peak learning rate, > 0
  double weight_decay = 1e-5;    // AdamW decoupled weight decay, >= 0
  int epochs = 100;              // passes over the anchors, >= 1
  int batch_size = 32;           // anchors per optimiser step (over all processes), >= 1
  int val_batch_size = 64;       // validation batch, >= 1
  double warmup_fraction = 0.1;  // of all steps, [0, 1)
  double margin = 0.75;          // triplet margin (L2), > 0
  std::string mining = "none";   // none (dataset triplets) | batch_hard | semi_hard (added to the triplet loss)
  // (ours) How many of an anchor's K dataset triplets an epoch trains on; the paper samples "20 per
  // entry" and does not say. one: each epoch visits every anchor once with one triplet drawn at
  // random. all: each epoch visits every (anchor, triplet) pair once in a shuffled order, so an epoch
  // has K times the positions and steps (the schedule, checkpoints and per-epoch validation follow
  // the longer epoch). With balance_stages, all draws N x K positions with replacement, every stage
  // equally likely, each with a triplet drawn at random (no visit-once guarantee). With
  // nearest_negatives, an anchor's K visits share its one mined negative of the epoch. A checkpoint
  // resumes only under the setting it was written with.
  std::string triplets_per_anchor = "one";  // one | all
  // (ours) Negatives mined by current embedding distance over the whole training split: at the start
  // of each epoch every entry is embedded and each anchor's negative is drawn from its
  // `nearest_negatives` most similar entries of another stage (0 = off: the dataset's negative).
  // Positives stay the dataset's (same stage, another volume).
  int nearest_negatives = 0;  // pool size, [0, 4096]
  // (ours) Draw each epoch's anchors with replacement so that every stage is equally likely (the
  // rarest stage, Return completed, is ~2 % of dataset A); false: every entry once, shuffled.
  bool balance_stages = false;
  // (ours) Normalised-softmax stage term beside the triplet loss: one learnable proxy per stage, and
  // the cross-entropy of proxy_scale x cosine(anchor embedding, proxy) against the anchor's stage,
  // added with this weight (0 = off, the paper's triplet loss alone). The proxies exist only during
  // training; retrieval stays cosine top-k over the database.
  double proxy_weight = 0.0;  // >= 0
  double proxy_scale = 16.0;  // inverse temperature of the proxy logits, > 0
  // (ours) With this probability, each training anchor's previous stage is replaced, for that step, by
  // an adjacent one (the stage before or after it, half each): the query a closed loop makes after
  // its own transition came a step early or late. Positives, negatives and the database keep their
  // recorded previous stage. 0 = off (the paper's inputs). Without it the retriever learns that the
  // previous stage decides, and in the closed loop one premature "Examine bifurcation" retrieves
  // only bifurcation contexts from then on.
  double previous_stage_noise = 0.0;  // [0, 1]
  // (ours) Which swaps previous_stage_noise makes. "adjacent": the stage before or after, whatever
  // it is ("no previous stage" below the first). "same_motion": only between two adjacent stages
  // with the same motion phase and next API (Workflow::same_motion_as_next; carotid: 1 <-> 2 <-> 3),
  // the early or late answers after which the probe moved as the right one would, so that the loop
  // can go on; elsewhere the previous stage still tells the forward pass from the return.
  std::string previous_stage_noise_scope = "adjacent";
  // (ours) Cross-fitting: with holdout_folds = K >= 2, the dataset's training subjects (sorted by name)
  // are dealt into K folds (the i-th to fold i mod K) and fold holdout_fold's subjects are left out
  // of training and of the database (extra datasets' subjects stay in). icl's --fold-retriever takes
  // the K such retrievers to retrieve each training sample's contexts with a retriever that never saw
  // its subject, as a test query's are (rag/steps.h). 0 = off: every training subject.
  int holdout_folds = 0;             // 0 or [2, 64]
  int holdout_fold = 0;              // [0, holdout_folds)
  int checkpoint_every_steps = 500;  // >= 1
  int top_k = 2;                     // validation Top@k, >= 1
  std::string backend = "auto";      // data-parallel c10d backend: auto | gloo | nccl (auto: nccl for CUDA tensors)
  std::uint64_t seed = 0;            // batch order, triplet choice and dropout
  template <class V>
  void fields(V& v);
};

// One split, in memory. Row i is dataset A entry i.
struct RetrieverData {
  at::Tensor inputs;    // (N, input_dim) float32: retriever_input rows
  at::Tensor stages;    // (N) int64, 1-based stage of the last frame
  at::Tensor subjects;  // (N) int64 subject index
  at::Tensor triplets;  // (N, K, 2) int64: K sampled [positive, negative] rows per anchor (training split)
  // For previous_stage_noise: (N) int64 previous stage of each row (0 = none) and the (S + 1, E)
  // stage-embedding table whose rows end each input (retriever_input's layout).
  at::Tensor previous;
  at::Tensor stage_table;
  // For previous_stage_noise_scope "same_motion": (S + 1) bool, row s = Workflow::same_motion_as_next(s)
  // (row 0, no previous stage: false).
  at::Tensor same_motion_next;
  std::int64_t size() const { return inputs.defined() ? inputs.size(0) : 0; }
  void validate(const std::string& name) const;
};

// The anchors of one training epoch, in order: (N) stages int64 -> N row indices. A permutation of
// 0..N-1, or with balance_stages N draws with replacement, every stage equally likely. A function of
// (stages, seed, epoch) only.
std::vector<std::int64_t> epoch_anchor_order(const at::Tensor& stages, std::uint64_t seed, std::int64_t epoch,
                                             bool balance_stages);

// What one training epoch visits, position by position: the anchor row and which of its K dataset
// triplets (0..K-1). N positions with triplets_per_anchor "one", N x K with "all" (see
// RetrieverTrainOptions). A function of (stages, K, seed, epoch, the two switches) only; this is the
// order train_retriever trains in.
struct EpochPositions {
  std::vector<std::int64_t> anchors;   // row indices into the training split
  std::vector<std::int64_t> triplets;  // triplet index per position, [0, K)
};
EpochPositions epoch_positions(const at::Tensor& stages, std::int64_t triplets_per_row, std::uint64_t seed,
                               std::int64_t epoch, bool balance_stages, const std::string& triplets_per_anchor);

struct RetrieverTrainResult {
  std::int64_t steps = 0;
  double final_train_loss = 0.0;
  nlohmann::json last_validation;  // {"val_loss", "val_top1", ...} or null
  bool resumed = false;
};

// Trains into out_dir: checkpoint/ (resumable state), metrics.jsonl, retriever.safetensors (weights)
// and retriever.yaml (model options) at the end. Only rank 0 writes. `max_steps` >= 0 stops early
// after that many total steps with a checkpoint (for tests of resume).
RetrieverTrainResult train_retriever(const RetrieverTrainOptions& options, const RetrieverData& train,
                                     const RetrieverData* validation, const std::filesystem::path& out_dir,
                                     train::ProcessGroup& group, std::int64_t max_steps = -1);

// Embeds rows (N, input_dim) in batches without autograd -> (N, output_dim).
at::Tensor embed_all(ResMlp& model, const at::Tensor& inputs, int batch_size);

// A saved retriever is a folder (a train-retriever output, a bundle's retriever/) with two files:
// kRetrieverWeightsFile, safetensors whose metadata carries format = kRetrieverFormat and
// format_version = kRetrieverFormatVersion (as a decimal string), and kRetrieverOptionsFile, the
// ResMlpOptions as YAML (strict: unknown keys are errors).
inline constexpr const char* kRetrieverWeightsFile = "retriever.safetensors";
inline constexpr const char* kRetrieverOptionsFile = "retriever.yaml";
inline constexpr const char* kRetrieverFormat = "ragruss.retriever";
inline constexpr int kRetrieverFormatVersion = 1;

// Loads a retriever folder. Throws an Error naming the file when a file is missing (kind
// missing_file), when the weights' format or format_version is not this one, when the options file
// is malformed, or when the weights do not match the options.
ResMlp load_retriever(const std::filesystem::path& dir);
void save_retriever(const std::filesystem::path& dir, ResMlp& model);

}  // namespace ragruss::rag
