#pragma once
// The retriever (DESIGN 7): ResMLP over [CLS(I_t), CLS(I_t-D), stage embedding] -> 256, trained with
// a triplet loss; retrieval by cosine similarity.
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <string>

namespace ragruss::rag {

struct ResMlpOptions {
  // 2 x vision width + stage embedding width (paper: 2 x 768 + 16 = 1552). 0 = taken from the training
  // inputs (train_retriever resolves it and writes the resolved value to retriever.yaml); the model
  // itself needs it resolved (> 0).
  int input_dim = 0;
  int hidden_dim = 512;          // residual block width, [8, 16384]
  int blocks = 2;                // residual blocks, [0, 64]
  int output_dim = 256;          // embedding width, [2, 16384]
  double dropout = 0.0;          // inside blocks, [0, 1)
  bool normalize_output = true;  // L2-normalise embeddings (cosine retrieval; triplet margin on the sphere)
  // (ours) Standardise each input dimension with the training split's mean and standard deviation,
  // kept as buffers `input_mean` / `input_std` in the weights file. Raw CLS features and the 16-d
  // stage embedding (entries 0.1 apart) differ in scale by orders of magnitude; without this the
  // previous stage barely reaches the first layer.
  bool standardize_input = false;
  template <class V>
  void fields(V& v);
};

// pre-norm residual block: x + W2 GELU(W1 LN(x))
class ResBlockImpl : public torch::nn::Module {
 public:
  ResBlockImpl(int width, double dropout);
  at::Tensor forward(const at::Tensor& x);  // (B, width) float32

 private:
  torch::nn::LayerNorm norm{nullptr};
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
  torch::nn::Dropout drop{nullptr};
};
TORCH_MODULE(ResBlock);

class ResMlpImpl : public torch::nn::Module {
 public:
  explicit ResMlpImpl(const ResMlpOptions& options);
  // x: (B, input_dim) float32 -> (B, output_dim) float32 (unit norm when normalize_output)
  at::Tensor forward(const at::Tensor& x);
  const ResMlpOptions& options() const { return options_; }
  // Sets input_mean / input_std from training inputs (N, input_dim) float32 (a dimension with no
  // spread keeps std 1). No-op unless standardize_input.
  void set_input_statistics(const at::Tensor& inputs);

 private:
  ResMlpOptions options_;
  at::Tensor input_mean, input_std;  // (input_dim) float32 buffers, when standardize_input
  torch::nn::Linear input{nullptr}, output{nullptr};
  torch::nn::ModuleList blocks{nullptr};
};
TORCH_MODULE(ResMlp);

// Builds retriever inputs: [cls_last, cls_first, stage_embedding[prev_stage]].
// cls_last, cls_first: (B, D) float32; prev_stage: (B) int64 in [0, S]; stage_embeddings: (S + 1, E)
// float32 whose row 0 is "no previous stage". Returns (B, 2D + E) float32.
at::Tensor retriever_input(const at::Tensor& cls_last, const at::Tensor& cls_first, const at::Tensor& prev_stage,
                           const at::Tensor& stage_embeddings);

// Mean over the batch of max(0, |a - p| - |a - n| + margin), L2 distances. (B, E) each.
at::Tensor triplet_loss(const at::Tensor& anchor, const at::Tensor& positive, const at::Tensor& negative,
                        double margin);

// Online mining within a batch of embeddings (B, E) with stage labels (B) and subject ids (B):
// positives = same stage, other subject; negatives = other stage. "batch_hard": hardest positive and
// hardest negative per anchor; "semi_hard": hardest negative farther than the positive (else hardest).
// Anchors with no valid positive or negative are skipped; returns 0 when none is valid.
at::Tensor mined_triplet_loss(const at::Tensor& embeddings, const at::Tensor& stages, const at::Tensor& subjects,
                              double margin, const std::string& mode);

}  // namespace ragruss::rag
