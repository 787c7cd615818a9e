#pragma once
// LLaMA as Hugging Face `LlamaForCausalLM` defines it: RMSNorm computed in fp32, rotate_half rotary
// embeddings with rope_theta, grouped-query attention, SwiGLU MLP, tied or untied output embeddings.
// Parameter names equal the Hugging Face keys ("model.layers.0.self_attn.q_proj.weight"), so a
// checkpoint loads without renaming. Device-agnostic: every tensor is created on the weights' device.
//
// Precision (set_precision, LlamaLoadOptions):
//   fp32           every weight and activation float32.
//   bf16_native    every weight and activation bfloat16, libtorch's bf16 kernels: what HF's
//                  model.to(torch.bfloat16) computes (RMSNorm statistics and softmax in fp32). Fast on
//                  CUDA and on CPUs with AVX512 (oneDNN; AVX512-BF16/AMX), a scalar loop elsewhere.
//   bf16_emulated  the same numbers without bf16 kernels: float32 tensors that hold bf16 values.
//                  Weights are rounded to bf16 once; every activation is rounded to bf16 where native
//                  mode would store a bf16 result (matmul and attention outputs, residual sums, the
//                  RMSNorm output, rotary products, SwiGLU), so the matmul inputs are bf16 values;
//                  products are accumulated by the fp32 GEMM. For CPUs without fast bf16 kernels.
//                  Products accumulate in fp32 as in oneDNN's and CUDA's bf16 kernels; libtorch 1.13's
//                  CPU fallback differs in two places (measured): probabilities @ V accumulates in bf16
//                  (each product and partial sum rounded) and bf16 silu rounds exp, 1 + . and the
//                  quotient, so there native and emulated logits differ by about one bf16 ulp.
#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ragruss/compat/precision.h"
#include "ragruss/core/config.h"

namespace ragruss::llm {

// The architecture, as config.json describes it (the same keys; YAML for the embedded default).
struct LlamaConfig {
  std::int64_t vocab_size = 32000;         // tokens
  std::int64_t hidden_size = 4096;         // model width D
  std::int64_t intermediate_size = 11008;  // SwiGLU width
  std::int64_t num_hidden_layers = 32;
  std::int64_t num_attention_heads = 32;        // query heads H; D % H == 0
  std::int64_t num_key_value_heads = 0;         // key/value heads (GQA); 0 = num_attention_heads
  double rms_norm_eps = 1e-6;                   // RMSNorm epsilon, > 0
  double rope_theta = 10000.0;                  // rotary base, > 0
  std::int64_t max_position_embeddings = 4096;  // longest sequence the cache and positions accept
  std::string hidden_act = "silu";              // only silu (SwiGLU)
  bool tie_word_embeddings = false;             // lm_head shares model.embed_tokens.weight
  std::int64_t bos_token_id = 1;
  std::int64_t eos_token_id = 2;
  std::int64_t pad_token_id = 0;  // fills finished sequences in batched generation

  std::int64_t kv_heads() const { return num_key_value_heads > 0 ? num_key_value_heads : num_attention_heads; }
  std::int64_t head_dim() const { return hidden_size / num_attention_heads; }

  template <class V>
  void fields(V& v) {
    v("vocab_size", vocab_size, config::at_least(1));
    v("hidden_size", hidden_size, config::at_least(1));
    v("intermediate_size", intermediate_size, config::at_least(1));
    v("num_hidden_layers", num_hidden_layers, config::at_least(1));
    v("num_attention_heads", num_attention_heads, config::at_least(1));
    v("num_key_value_heads", num_key_value_heads, config::at_least(0));
    v("rms_norm_eps", rms_norm_eps, config::positive());
    v("rope_theta", rope_theta, config::positive());
    v("max_position_embeddings", max_position_embeddings, config::at_least(1));
    v("hidden_act", hidden_act, config::one_of({"silu"}));
    v("tie_word_embeddings", tie_word_embeddings);
    v("bos_token_id", bos_token_id, config::at_least(0));
    v("eos_token_id", eos_token_id, config::at_least(0));
    v("pad_token_id", pad_token_id, config::at_least(0));
  }
  // Head counts divide the width, token ids lie inside the vocabulary.
  void validate() const;
};

// Parses a Hugging Face config.json. model_type must be "llama"; rope_scaling (unless null), a
// hidden_act other than silu, attention_bias / mlp_bias true and unknown value types are errors
// naming `source` and the key. Unrelated keys (architectures, torch_dtype, ...) are ignored.
LlamaConfig config_from_hf_json(const nlohmann::json& json, const std::string& source);
// The config.json a merged export writes (model_type llama, architectures LlamaForCausalLM).
nlohmann::json config_to_hf_json(const LlamaConfig& config, const std::string& torch_dtype);

// Key/value cache for incremental decoding: per layer (B, Hkv, T, Dh) in the model dtype, plus the
// attention mask of every cached position. Growing (torch::cat per step) unless `capacity` > 0, in
// which case the first append preallocates (B, Hkv, capacity, Dh) and later appends write in place.
class KvCache {
 public:
  explicit KvCache(std::int64_t num_layers, std::int64_t capacity = 0);
  std::int64_t length() const { return length_; }  // cached positions
  std::int64_t num_layers() const { return static_cast<std::int64_t>(k_.size()); }
  std::int64_t capacity() const { return capacity_; }
  bool empty() const { return length_ == 0; }
  // (B, T) int64 1 = real token, 0 = padding; undefined while empty.
  const at::Tensor& mask() const { return mask_; }
  // Cached keys and values of `layer`, each (B, Hkv, length(), Dh); undefined while empty.
  std::pair<at::Tensor, at::Tensor> layer(std::int64_t layer) const;
  void clear();

  // Internal to the model: append this step's keys/values of `layer` and return the full views.
  std::pair<at::Tensor, at::Tensor> append(std::int64_t layer, const at::Tensor& k, const at::Tensor& v);
  void append_mask(const at::Tensor& mask_step);  // (B, T_step) int64, called once per forward
  void advance(std::int64_t steps);               // after all layers appended

 private:
  std::vector<at::Tensor> k_, v_;
  at::Tensor mask_;
  std::int64_t length_ = 0;
  std::int64_t capacity_ = 0;
};

using compat::Precision;  // compat/precision.h

// x rounded to the nearest bf16 values, returned as float32, bit for bit as
// x.to(kBFloat16).to(kFloat) (round-to-nearest-even; NaN stays NaN). x float32 (other dtypes are
// converted); differentiable as the conversions (the gradient passes unchanged).
at::Tensor round_to_bf16(const at::Tensor& x);

// Mixed into every LLaMA module: set by LlamaForCausalLMImpl::set_precision.
struct Bf16Emulation {
  bool emulate_bf16 = false;
  // round_to_bf16(x) when emulating; x itself otherwise.
  at::Tensor round(const at::Tensor& x) const;
};

// Linear projection without bias whose weight is the HF key "<name>.weight", with an optional LoRA
// adapter: y = x W^T + scaling * dropout(x) A^T B^T, A (r, in) as "<name>.lora_A.weight",
// B (out, r) as "<name>.lora_B.weight".
class ProjectionImpl : public torch::nn::Module, public Bf16Emulation {
 public:
  ProjectionImpl(std::int64_t in_features, std::int64_t out_features);
  at::Tensor forward(const at::Tensor& x);  // (..., in) -> (..., out)

  // Adds an adapter (A kaiming-uniform a = sqrt(5) as PEFT initialises it, drawn from a CPU
  // generator seeded with `seed`; B zero). Throws if one exists.
  void add_lora(std::int64_t r, double alpha, double dropout, std::uint64_t seed);
  bool has_lora() const { return !lora_A.is_empty(); }
  double lora_scaling() const { return lora_scaling_; }
  // W += scaling * B A, then removes the adapter.
  void merge_lora();
  // Restarts the adapter's dropout stream from `seed` (a training step reseeds every adapter, so a
  // resumed run draws the masks an uninterrupted one would).
  void reseed_lora_dropout(std::uint64_t seed);

  std::int64_t in_features, out_features;
  at::Tensor weight;                  // (out, in)
  torch::nn::Linear lora_A{nullptr};  // (r, in) weight, registered only with an adapter
  torch::nn::Linear lora_B{nullptr};  // (out, r) weight

 private:
  double lora_scaling_ = 0.0;
  double lora_dropout_ = 0.0;
  at::Generator dropout_generator_;  // CPU generator: dropout masks reproducible per seed
};
TORCH_MODULE(Projection);

class RmsNormImpl : public torch::nn::Module, public Bf16Emulation {
 public:
  RmsNormImpl(std::int64_t dim, double eps);
  at::Tensor forward(const at::Tensor& x);  // (..., D)
  at::Tensor weight;                        // (D)
  double eps;
};
TORCH_MODULE(RmsNorm);

class LlamaAttentionImpl : public torch::nn::Module, public Bf16Emulation {
 public:
  explicit LlamaAttentionImpl(const LlamaConfig& config);
  // x (B, T, D); cos/sin (B, T, Dh) in x's dtype; mask additive (B, 1, T, Tk) float32 or undefined.
  at::Tensor forward(const at::Tensor& x, const at::Tensor& cos, const at::Tensor& sin, const at::Tensor& mask,
                     KvCache* cache, std::int64_t layer);
  Projection q_proj{nullptr}, k_proj{nullptr}, v_proj{nullptr}, o_proj{nullptr};
  std::int64_t heads, kv_heads, head_dim;
};
TORCH_MODULE(LlamaAttention);

class LlamaMlpImpl : public torch::nn::Module, public Bf16Emulation {
 public:
  explicit LlamaMlpImpl(const LlamaConfig& config);
  at::Tensor forward(const at::Tensor& x);  // down(silu(gate(x)) * up(x))
  Projection gate_proj{nullptr}, up_proj{nullptr}, down_proj{nullptr};
};
TORCH_MODULE(LlamaMlp);

class LlamaDecoderLayerImpl : public torch::nn::Module, public Bf16Emulation {
 public:
  explicit LlamaDecoderLayerImpl(const LlamaConfig& config);
  at::Tensor forward(const at::Tensor& x, const at::Tensor& cos, const at::Tensor& sin, const at::Tensor& mask,
                     KvCache* cache, std::int64_t layer);
  LlamaAttention self_attn{nullptr};
  LlamaMlp mlp{nullptr};
  RmsNorm input_layernorm{nullptr}, post_attention_layernorm{nullptr};
};
TORCH_MODULE(LlamaDecoderLayer);

// The decoder stack ("model." in HF keys).
class LlamaModelImpl : public torch::nn::Module, public Bf16Emulation {
 public:
  explicit LlamaModelImpl(const LlamaConfig& config);
  // inputs_embeds (B, T, D) in the model dtype; attention_mask (B, T) of this step's tokens
  // (1 = real, 0 = padding) or undefined (all real). Returns final-normed hidden states (B, T, D).
  at::Tensor forward(const at::Tensor& inputs_embeds, const at::Tensor& attention_mask, KvCache* cache);
  torch::nn::Embedding embed_tokens{nullptr};
  torch::nn::ModuleList layers{nullptr};
  RmsNorm norm{nullptr};
  LlamaConfig config;
};
TORCH_MODULE(LlamaModel);

class LlamaForCausalLMImpl : public torch::nn::Module {
 public:
  explicit LlamaForCausalLMImpl(const LlamaConfig& config);

  // input_ids (B, T) int64 -> logits (B, T, V) float32. attention_mask (B, T) of this step's
  // tokens (1 real, 0 padding; left or right padding) or undefined. With a cache, only the new
  // tokens are passed; positions continue from the cached real tokens.
  at::Tensor forward(const at::Tensor& input_ids, const at::Tensor& attention_mask = {}, KvCache* cache = nullptr);
  // The same from input embeddings (B, T, D) (text embeddings with visual tokens spliced in).
  at::Tensor forward_embeds(const at::Tensor& inputs_embeds, const at::Tensor& attention_mask = {},
                            KvCache* cache = nullptr);
  // Final-normed hidden states (B, T, D) in the model dtype, without the output projection.
  at::Tensor hidden(const at::Tensor& inputs_embeds, const at::Tensor& attention_mask = {}, KvCache* cache = nullptr);
  // (B, T, D) hidden -> (B, T, V) float32 logits.
  at::Tensor logits_from_hidden(const at::Tensor& hidden);
  // Token embeddings: ids (B, T) int64 -> (B, T, D) in the model dtype.
  at::Tensor embed(const at::Tensor& input_ids);

  const LlamaConfig& config() const { return model->config; }
  // The dtype of weights and activations: kBFloat16 for bf16_native, kFloat otherwise (bf16_emulated
  // holds bf16 values in float32 tensors).
  at::ScalarType dtype() const;
  // Converts every weight (and LoRA adapter) for `precision` and switches the activation rounding.
  // Call after loading weights: rounding to bf16 is one-way (fp32 after bf16 keeps the bf16 values).
  void set_precision(Precision precision);
  Precision precision() const { return precision_; }
  // "fp32", "bf16 (native)" or "bf16 (emulated: bf16 operands, fp32 products)".
  std::string precision_description() const;
  at::Device device() const;
  // A cache sized for this model (capacity 0 = growing).
  KvCache make_cache(std::int64_t capacity = 0) const { return KvCache(model->config.num_hidden_layers, capacity); }

  LlamaModel model{nullptr};
  Projection lm_head{nullptr};  // null when tie_word_embeddings

 private:
  Precision precision_ = Precision::fp32;
};
TORCH_MODULE(LlamaForCausalLM);

struct LlamaLoadOptions {
  std::string precision = "fp32";  // fp32 | bf16: weights and activations rounded to bf16
  // bf16 matrix products: native (libtorch's bf16 kernels: CUDA, CPUs with AVX512/AMX), emulated
  // (bf16 values in float32 tensors, fp32 GEMM: the same rounding on CPUs whose bf16 GEMM is a slow
  // scalar loop), auto (native on non-CPU devices and on CPUs with fast bf16 kernels, see
  // compat::cpu_has_fast_bf16; emulated otherwise). Ignored for fp32.
  std::string bf16_matmul = "auto";
  std::string device = "cpu";  // torch device string ("cpu", "cuda:0")
  template <class V>
  void fields(V& v) {
    v("precision", precision, config::one_of({"fp32", "bf16"}));
    v("bf16_matmul", bf16_matmul, config::one_of({"auto", "native", "emulated"}));
    v("device", device);
  }
};
// "fp32" -> kFloat, "bf16" -> kBFloat16; anything else throws.
at::ScalarType precision_dtype(const std::string& precision);
// What `options` mean on its device and this CPU (auto resolved); bad strings throw naming the key.
Precision resolve_precision(const LlamaLoadOptions& options);
using compat::precision_name;  // "fp32", "bf16 (native)", "bf16 (emulated: bf16 operands, fp32 products)"

// Builds the model from <dir>/config.json and loads its weights (model.safetensors, sharded
// safetensors, pytorch_model.bin or sharded .bin; rotary_emb.inv_freq buffers skipped). Missing
// keys, unexpected keys and shapes that disagree with config.json throw one Error naming the folder.
// The model is in eval mode, in resolve_precision(options), on options.device.
LlamaForCausalLM load_llama(const std::filesystem::path& dir, const LlamaLoadOptions& options = {});
// A freshly initialised model (weights N(0, 0.02) as HF's initializer_range, norms 1), seeded; drawn
// in fp32, then converted to resolve_precision(options).
LlamaForCausalLM make_llama(const LlamaConfig& config, std::uint64_t seed, const LlamaLoadOptions& options = {});

// Next-token cross entropy: logits (B, T, V) float32, labels (B, T) int64 with -100 = ignored;
// position t predicts labels[t + 1] (the HF shift). Mean over labelled tokens.
at::Tensor causal_lm_loss(const at::Tensor& logits, const at::Tensor& labels);

inline constexpr std::int64_t kIgnoreIndex = -100;  // label of tokens that carry no loss (HF/LLaVA)

}  // namespace ragruss::llm
