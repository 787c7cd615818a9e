#pragma once
// CLIP vision transformer, numerically as transformers' CLIPVisionTransformer (the `vision_model` of
// CLIPVisionModel and CLIPModel). Submodule and parameter names equal the Hugging Face keys below
// `vision_model.`, so checkpoint::load_into fills it without renaming:
//   embeddings.{class_embedding, patch_embedding.weight, position_embedding.weight}, pre_layrnorm,
//   encoder.layers.N.{self_attn.{q,k,v,out}_proj, layer_norm1, mlp.{fc1,fc2}, layer_norm2}, post_layernorm
// (HF's `embeddings.position_ids` buffer is not a module buffer here: positions are always 0..P.)
#include <torch/torch.h>

#include "ragruss/compat/precision.h"
#include "ragruss/vision/vision_config.h"

namespace ragruss::vision {

// Matrix-product precision (compat/precision.h). Here: in bf16_native the matmul weights are stored
// bf16 and operands cast to bf16; in bf16_emulated they are rounded to bf16 values and multiplied by
// the fp32 GEMM. LayerNorm, softmax and the residual stream are fp32 in every mode.
using compat::Precision;
struct ComputeMode {
  Precision precision = Precision::fp32;
  bool round_bf16() const { return precision == Precision::bf16_emulated; }
};

class ClipVisionEmbeddingsImpl : public torch::nn::Module {
 public:
  explicit ClipVisionEmbeddingsImpl(const VisionConfig& config);
  // pixels (B, C, image_size, image_size) float32 -> (B, 1 + P, D) float32.
  torch::Tensor forward(const torch::Tensor& pixels, const ComputeMode& mode = {});

  torch::Tensor class_embedding;                     // (D)
  torch::nn::Conv2d patch_embedding{nullptr};        // (D, C, p, p), no bias; applied as one matmul
  torch::nn::Embedding position_embedding{nullptr};  // (1 + P, D)

 private:
  VisionConfig config_;
};
TORCH_MODULE(ClipVisionEmbeddings);

class ClipAttentionImpl : public torch::nn::Module {
 public:
  explicit ClipAttentionImpl(const VisionConfig& config);
  // x (B, T, D) in the weights' dtype -> (B, T, D) in the weights' dtype.
  torch::Tensor forward(const torch::Tensor& x, const ComputeMode& mode = {});

  torch::nn::Linear q_proj{nullptr}, k_proj{nullptr}, v_proj{nullptr}, out_proj{nullptr};

 private:
  int64_t heads_, head_dim_;
  double scale_;
};
TORCH_MODULE(ClipAttention);

class ClipMlpImpl : public torch::nn::Module {
 public:
  explicit ClipMlpImpl(const VisionConfig& config);
  torch::Tensor forward(const torch::Tensor& x, const ComputeMode& mode = {});  // (B, T, D) -> (B, T, D)

  torch::nn::Linear fc1{nullptr}, fc2{nullptr};

 private:
  std::string activation_;
};
TORCH_MODULE(ClipMlp);

class ClipEncoderLayerImpl : public torch::nn::Module {
 public:
  explicit ClipEncoderLayerImpl(const VisionConfig& config);
  // Pre-norm residual block. h (B, T, D) float32 (the residual stream stays fp32 in every precision).
  torch::Tensor forward(const torch::Tensor& h, const ComputeMode& mode = {});

  ClipAttention self_attn{nullptr};
  torch::nn::LayerNorm layer_norm1{nullptr};
  ClipMlp mlp{nullptr};
  torch::nn::LayerNorm layer_norm2{nullptr};
};
TORCH_MODULE(ClipEncoderLayer);

class ClipEncoderImpl : public torch::nn::Module {
 public:
  explicit ClipEncoderImpl(const VisionConfig& config);
  torch::nn::ModuleList layers{nullptr};  // ClipEncoderLayer
};
TORCH_MODULE(ClipEncoder);

// Hidden states by Hugging Face's index: hidden_states[0] = pre_layrnorm(embeddings) (the input of
// layer 0), hidden_states[i] = output of layer i (1 <= i <= L); HF's last_hidden_state is [L]. None of
// them has post_layernorm applied (pooled() does, to the CLS token).
class ClipVisionTransformerImpl : public torch::nn::Module {
 public:
  explicit ClipVisionTransformerImpl(const VisionConfig& config);

  // Python-style index into hidden_states (L + 1 entries; -1 = last, -2 = second-last) -> 0..L.
  // Out of range throws ragruss::Error.
  int resolve_layer(int layer) const;
  // pixels (B, C, image_size, image_size) float32 -> hidden_states[layer] (B, 1 + P, D) float32,
  // running only the layers it needs.
  torch::Tensor hidden_state(const torch::Tensor& pixels, int layer);
  // last_hidden_state (B, 1 + P, D) -> HF pooler_output post_layernorm(CLS) (B, D) float32.
  torch::Tensor pooled(const torch::Tensor& last_hidden_state);

  // Converts the matmul weights (projections, MLP, patch embedding) for `precision`; LayerNorms and
  // the class/position embeddings stay fp32. Call after loading weights: bf16 rounding is one-way.
  void set_precision(Precision precision);
  Precision precision() const { return mode_.precision; }
  // Random initialisation (seeded, reproducible): normal(0, init_std) weights, zero biases, unit norms.
  void init_random(std::uint64_t seed, double init_std = 0.02);

  const VisionConfig& config() const { return config_; }

  ClipVisionEmbeddings embeddings{nullptr};
  torch::nn::LayerNorm pre_layrnorm{nullptr};  // HF's spelling
  ClipEncoder encoder{nullptr};
  torch::nn::LayerNorm post_layernorm{nullptr};

 private:
  VisionConfig config_;
  ComputeMode mode_;
  std::vector<ClipEncoderLayer> layer_list_;  // the same modules as encoder->layers, typed
};
TORCH_MODULE(ClipVisionTransformer);

// Copies `from`'s weights into `to`, a model of the same architecture except for patch_size (and so
// its patch grid): every weight but the patch and position embeddings is copied as is. The patch
// embedding is resized so that a new patch's token equals the old embedding of that patch resampled
// bilinearly to the old patch size (w_new = B^T w_old, B the bilinear resize new -> old; FlexiViT's
// resize, exact in this direction); the position embeddings of the patch grid are interpolated
// bilinearly to the new grid (the CLS position is kept). A finer grid starts as the old encoder
// looking at a magnified image, and training adapts it from there.
void load_resized_patch_grid(ClipVisionTransformerImpl& to, const ClipVisionTransformerImpl& from);

}  // namespace ragruss::vision
