#include "ragruss/llm/llama.h"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/Parallel.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/compat/cpu.h"
#include "ragruss/compat/torch.h"
#include "ragruss/core/error.h"
#include "ragruss/core/json_fields.h"
#include "ragruss/core/rng.h"

namespace ragruss::llm {

// ---- config ------------------------------------------------------------------------------------
void LlamaConfig::validate() const {
  RAGRUSS_CHECK(hidden_size % num_attention_heads == 0,
                "hidden_size " << hidden_size << " is not a multiple of num_attention_heads " << num_attention_heads);
  RAGRUSS_CHECK(head_dim() % 2 == 0, "head dimension " << head_dim() << " must be even for rotary embeddings");
  RAGRUSS_CHECK(
      num_attention_heads % kv_heads() == 0,
      "num_attention_heads " << num_attention_heads << " is not a multiple of num_key_value_heads " << kv_heads());
  RAGRUSS_CHECK(bos_token_id < vocab_size && eos_token_id < vocab_size && pad_token_id < vocab_size,
                "bos/eos/pad token ids (" << bos_token_id << ", " << eos_token_id << ", " << pad_token_id
                                          << ") must be below vocab_size " << vocab_size);
}

namespace {

// Token ids may be an integer or (newer configs) a list; the first one is the id.
void json_token_id(const nlohmann::json& j, const char* key, std::int64_t& out, const std::string& source) {
  auto it = j.find(key);
  if (it == j.end() || it->is_null()) return;
  if (it->is_array() && !it->empty()) {
    RAGRUSS_CHECK((*it)[0].is_number_integer(), source << ": " << key << ": expected integer ids, got " << it->dump());
    out = (*it)[0].get<std::int64_t>();
    return;
  }
  RAGRUSS_CHECK(it->is_number_integer(), source << ": " << key << ": expected an integer, got " << it->dump());
  out = it->get<std::int64_t>();
}

}  // namespace

LlamaConfig config_from_hf_json(const nlohmann::json& j, const std::string& source) {
  RAGRUSS_CHECK(j.is_object(), source << ": expected a JSON object");
  auto type = j.find("model_type");
  RAGRUSS_CHECK(type != j.end() && type->is_string(), source << ": model_type: missing (expected \"llama\")");
  RAGRUSS_CHECK(type->get<std::string>() == "llama",
                source << ": model_type: \"" << type->get<std::string>() << "\" is not supported (expected \"llama\")");
  auto scaling = j.find("rope_scaling");
  RAGRUSS_CHECK(scaling == j.end() || scaling->is_null(),
                source << ": rope_scaling: " << scaling->dump() << " is not supported (only plain rotary embeddings)");
  for (const char* key : {"attention_bias", "mlp_bias"}) {
    auto it = j.find(key);
    RAGRUSS_CHECK(it == j.end() || it->is_null() || (it->is_boolean() && !it->get<bool>()),
                  source << ": " << key << ": " << it->dump() << " is not supported (projections have no bias)");
  }
  LlamaConfig c;
  c.max_position_embeddings = 2048;  // HF LlamaConfig default when the key is absent
  // "<source>: <key>: expected ..."; token ids may also be lists, read below.
  const char* token_ids[] = {"bos_token_id", "eos_token_id", "pad_token_id"};
  json_fields::read_fields(j, c, source + ": ", {token_ids[0], token_ids[1], token_ids[2]});
  if (!j.contains("num_key_value_heads") || j["num_key_value_heads"].is_null())
    c.num_key_value_heads = c.num_attention_heads;  // HF: no grouped-query attention
  json_token_id(j, token_ids[0], c.bos_token_id, source);
  json_token_id(j, token_ids[1], c.eos_token_id, source);
  json_token_id(j, token_ids[2], c.pad_token_id, source);
  RAGRUSS_CHECK(c.hidden_act == "silu",
                source << ": hidden_act: \"" << c.hidden_act << "\" is not supported (expected silu)");
  for (auto [name, value] : {std::pair<const char*, std::int64_t>{"vocab_size", c.vocab_size},
                             {"hidden_size", c.hidden_size},
                             {"intermediate_size", c.intermediate_size},
                             {"num_hidden_layers", c.num_hidden_layers},
                             {"num_attention_heads", c.num_attention_heads},
                             {"num_key_value_heads", c.num_key_value_heads},
                             {"max_position_embeddings", c.max_position_embeddings}})
    RAGRUSS_CHECK(value > 0, source << ": " << name << ": " << value << " must be positive");
  RAGRUSS_CHECK(c.rms_norm_eps > 0 && c.rope_theta > 0, source << ": rms_norm_eps and rope_theta must be positive");
  if (c.pad_token_id < 0) c.pad_token_id = 0;
  with_context(source, [&] { c.validate(); });
  return c;
}

nlohmann::json config_to_hf_json(const LlamaConfig& c, const std::string& torch_dtype) {
  return nlohmann::json{{"architectures", {"LlamaForCausalLM"}},
                        {"model_type", "llama"},
                        {"vocab_size", c.vocab_size},
                        {"hidden_size", c.hidden_size},
                        {"intermediate_size", c.intermediate_size},
                        {"num_hidden_layers", c.num_hidden_layers},
                        {"num_attention_heads", c.num_attention_heads},
                        {"num_key_value_heads", c.kv_heads()},
                        {"rms_norm_eps", c.rms_norm_eps},
                        {"rope_theta", c.rope_theta},
                        {"rope_scaling", nullptr},
                        {"max_position_embeddings", c.max_position_embeddings},
                        {"hidden_act", c.hidden_act},
                        {"tie_word_embeddings", c.tie_word_embeddings},
                        {"bos_token_id", c.bos_token_id},
                        {"eos_token_id", c.eos_token_id},
                        {"pad_token_id", c.pad_token_id},
                        {"torch_dtype", torch_dtype}};
}

at::ScalarType precision_dtype(const std::string& precision) {
  if (precision == "fp32") return at::kFloat;
  if (precision == "bf16") return at::kBFloat16;
  RAGRUSS_FAIL("precision \"" << precision << "\" is not supported (expected fp32 or bf16)");
}

Precision resolve_precision(const LlamaLoadOptions& o) {
  // Accelerators (CUDA, MPS) have bf16 kernels; on the CPU it depends on the instruction set.
  const bool fast = !torch::Device(o.device).is_cpu() || compat::cpu_has_fast_bf16();
  return compat::resolve_precision(o.precision, o.bf16_matmul, fast, "LLaMA options");
}

at::Tensor round_to_bf16(const at::Tensor& x) {
  // Tensors that autograd tracks, other devices and dtypes: through libtorch's conversions.
  if (x.requires_grad() || !x.is_cpu() || x.scalar_type() != at::kFloat) return x.to(at::kBFloat16).to(at::kFloat);
  // One pass over the bits instead of two conversions (libtorch 1.13, 2 threads, 512 x 2048: 0.6 ms
  // instead of 13-16 ms):
  // c10::BFloat16's round-to-nearest-even (add 0x7fff plus the lowest kept bit, drop the low 16
  // bits), NaN -> the quiet NaN 0x7fc0.
  const at::Tensor src = x.contiguous();
  at::Tensor out = at::empty_like(src);
  const float* in = src.data_ptr<float>();
  float* dst = out.data_ptr<float>();
  at::parallel_for(0, src.numel(), 1 << 15, [&](std::int64_t begin, std::int64_t end) {
    for (std::int64_t i = begin; i < end; ++i) {
      std::uint32_t u;
      std::memcpy(&u, in + i, 4);
      std::uint32_t r = (u + 0x7fffu + ((u >> 16) & 1u)) & 0xffff0000u;
      r = (u & 0x7fffffffu) > 0x7f800000u ? 0x7fc00000u : r;
      std::memcpy(dst + i, &r, 4);
    }
  });
  return out;
}

at::Tensor Bf16Emulation::round(const at::Tensor& x) const { return emulate_bf16 ? round_to_bf16(x) : x; }

// ---- KV cache ----------------------------------------------------------------------------------
KvCache::KvCache(std::int64_t num_layers, std::int64_t capacity)
    : k_(static_cast<std::size_t>(num_layers)), v_(static_cast<std::size_t>(num_layers)), capacity_(capacity) {
  RAGRUSS_CHECK(num_layers > 0 && capacity >= 0, "KV cache: " << num_layers << " layers, capacity " << capacity);
}

std::pair<at::Tensor, at::Tensor> KvCache::layer(std::int64_t layer) const {
  RAGRUSS_CHECK(layer >= 0 && layer < static_cast<std::int64_t>(k_.size()),
                "KV cache: layer " << layer << " out of range [0, " << k_.size() << ")");
  const auto& k = k_[static_cast<std::size_t>(layer)];
  const auto& v = v_[static_cast<std::size_t>(layer)];
  if (!k.defined()) return {};
  return {k.narrow(2, 0, length_), v.narrow(2, 0, length_)};
}

void KvCache::clear() {
  for (auto& t : k_) t = at::Tensor();
  for (auto& t : v_) t = at::Tensor();
  mask_ = at::Tensor();
  length_ = 0;
}

std::pair<at::Tensor, at::Tensor> KvCache::append(std::int64_t layer, const at::Tensor& k, const at::Tensor& v) {
  RAGRUSS_ASSERT(layer >= 0 && layer < static_cast<std::int64_t>(k_.size()));
  auto& kc = k_[static_cast<std::size_t>(layer)];
  auto& vc = v_[static_cast<std::size_t>(layer)];
  const std::int64_t steps = k.size(2);
  if (capacity_ > 0) {
    RAGRUSS_CHECK(length_ + steps <= capacity_,
                  "KV cache full: " << length_ << " cached + " << steps << " new positions > capacity " << capacity_);
    if (!kc.defined()) {
      kc = at::empty({k.size(0), k.size(1), capacity_, k.size(3)}, k.options());
      vc = at::empty({v.size(0), v.size(1), capacity_, v.size(3)}, v.options());
    }
    RAGRUSS_CHECK(kc.size(0) == k.size(0), "KV cache batch " << kc.size(0) << " vs step batch " << k.size(0));
    kc.narrow(2, length_, steps).copy_(k);
    vc.narrow(2, length_, steps).copy_(v);
    return {kc.narrow(2, 0, length_ + steps), vc.narrow(2, 0, length_ + steps)};
  }
  if (!kc.defined()) {
    kc = k;
    vc = v;
  } else {
    RAGRUSS_CHECK(kc.size(0) == k.size(0), "KV cache batch " << kc.size(0) << " vs step batch " << k.size(0));
    kc = at::cat({kc, k}, 2);
    vc = at::cat({vc, v}, 2);
  }
  return {kc, vc};
}

void KvCache::append_mask(const at::Tensor& mask_step) {
  mask_ = mask_.defined() ? at::cat({mask_, mask_step}, 1) : mask_step;
}

void KvCache::advance(std::int64_t steps) { length_ += steps; }

// ---- modules -----------------------------------------------------------------------------------
ProjectionImpl::ProjectionImpl(std::int64_t in, std::int64_t out) : in_features(in), out_features(out) {
  weight = register_parameter("weight", torch::empty({out, in}));
}

at::Tensor ProjectionImpl::forward(const at::Tensor& x) {
  at::Tensor y = round(torch::linear(x, weight));
  if (!has_lora()) return y;
  at::Tensor xd = x;
  if (is_training() && lora_dropout_ > 0.0) {
    if (x.is_cpu()) {
      // Own generator: the adapter's dropout masks depend only on its seed, not on global state.
      at::Tensor keep = at::empty(x.sizes(), x.options()).bernoulli_(1.0 - lora_dropout_, dropout_generator_);
      xd = x * keep / (1.0 - lora_dropout_);
    } else {
      xd = torch::dropout(x, lora_dropout_, true);
    }
  }
  return round(y + round(round(lora_B(round(lora_A(xd)))) * lora_scaling_));
}

void ProjectionImpl::add_lora(std::int64_t r, double alpha, double dropout, std::uint64_t seed) {
  RAGRUSS_CHECK(!has_lora(), "a LoRA adapter is already attached");
  RAGRUSS_CHECK(r > 0 && alpha > 0 && dropout >= 0 && dropout < 1,
                "LoRA r " << r << ", alpha " << alpha << ", dropout " << dropout << " out of range");
  at::Generator gen = at::detail::createCPUGenerator(seed);
  // kaiming_uniform_(a = sqrt(5)) on (r, in): gain sqrt(2 / (1 + 5)), bound gain * sqrt(3 / fan_in) = 1/sqrt(in).
  const double bound = 1.0 / std::sqrt(static_cast<double>(in_features));
  at::Tensor a = at::empty({r, in_features}, at::kFloat).uniform_(-bound, bound, gen);
  lora_A = register_module("lora_A", torch::nn::Linear(torch::nn::LinearOptions(in_features, r).bias(false)));
  lora_B = register_module("lora_B", torch::nn::Linear(torch::nn::LinearOptions(r, out_features).bias(false)));
  lora_A->to(weight.device(), weight.scalar_type());
  lora_B->to(weight.device(), weight.scalar_type());
  {
    torch::NoGradGuard no_grad;
    lora_A->weight.copy_(a);
    lora_B->weight.zero_();
  }
  lora_scaling_ = alpha / static_cast<double>(r);
  lora_dropout_ = dropout;
  dropout_generator_ = at::detail::createCPUGenerator(mix64(seed ^ 0x6c6f7261ull));
}

void ProjectionImpl::reseed_lora_dropout(std::uint64_t seed) {
  dropout_generator_ = at::detail::createCPUGenerator(mix64(seed ^ 0x6c6f7261ull));
}

void ProjectionImpl::merge_lora() {
  RAGRUSS_CHECK(has_lora(), "no LoRA adapter to merge");
  {
    torch::NoGradGuard no_grad;
    at::Tensor delta = at::matmul(lora_B->weight.to(at::kFloat), lora_A->weight.to(at::kFloat)) * lora_scaling_;
    weight.copy_(round(weight.to(at::kFloat) + delta).to(weight.scalar_type()));  // stays bf16 values
  }
  unregister_module("lora_A");
  unregister_module("lora_B");
  lora_A = torch::nn::Linear(nullptr);
  lora_B = torch::nn::Linear(nullptr);
  lora_scaling_ = 0.0;
}

RmsNormImpl::RmsNormImpl(std::int64_t dim, double eps_) : eps(eps_) {
  weight = register_parameter("weight", torch::ones({dim}));
}

at::Tensor RmsNormImpl::forward(const at::Tensor& x) {
  // As HF LlamaRMSNorm: statistics in fp32, then the weight times the input-dtype result.
  const auto input_dtype = x.scalar_type();
  at::Tensor h = x.to(at::kFloat);
  at::Tensor variance = h.pow(2).mean(-1, /*keepdim=*/true);
  h = h * at::rsqrt(variance + eps);
  return round(weight * round(h.to(input_dtype)));
}

namespace {
at::Tensor rotate_half(const at::Tensor& x) {
  const auto half = x.size(-1) / 2;
  return at::cat({-x.narrow(-1, half, half), x.narrow(-1, 0, half)}, -1);
}

// compat::scaled_dot_product_attention (causal, additive float32 mask) as its bf16 kernels round:
// the scores, the scaled scores and the probabilities are stored as bf16, softmax runs in fp32.
// q (B, H, Tq, Dh), k and v (B, H, Tk, Dh), float32 tensors holding bf16 values.
at::Tensor emulated_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, const at::Tensor& mask,
                              double scale, const Bf16Emulation& r) {
  const auto tq = q.size(-2), tk = k.size(-2);
  at::Tensor scores = r.round(r.round(at::matmul(q, k.transpose(-2, -1))) * scale);
  if (tq > 1) {
    auto upper = torch::ones({tq, tk}, torch::TensorOptions().dtype(torch::kBool).device(q.device())).triu(tk - tq + 1);
    scores = scores.masked_fill(upper, -std::numeric_limits<float>::infinity());
  }
  if (mask.defined()) scores = scores + mask;  // bf16 + float32 mask is float32 in native mode too
  return r.round(at::matmul(r.round(at::softmax(scores, -1)), v));
}
}  // namespace

LlamaAttentionImpl::LlamaAttentionImpl(const LlamaConfig& c)
    : heads(c.num_attention_heads), kv_heads(c.kv_heads()), head_dim(c.head_dim()) {
  q_proj = register_module("q_proj", Projection(c.hidden_size, heads * head_dim));
  k_proj = register_module("k_proj", Projection(c.hidden_size, kv_heads * head_dim));
  v_proj = register_module("v_proj", Projection(c.hidden_size, kv_heads * head_dim));
  o_proj = register_module("o_proj", Projection(heads * head_dim, c.hidden_size));
}

at::Tensor LlamaAttentionImpl::forward(const at::Tensor& x, const at::Tensor& cos, const at::Tensor& sin,
                                       const at::Tensor& mask, KvCache* cache, std::int64_t layer) {
  const auto b = x.size(0), t = x.size(1);
  at::Tensor q = q_proj(x).view({b, t, heads, head_dim}).transpose(1, 2);
  at::Tensor k = k_proj(x).view({b, t, kv_heads, head_dim}).transpose(1, 2);
  at::Tensor v = v_proj(x).view({b, t, kv_heads, head_dim}).transpose(1, 2);
  const at::Tensor c = cos.unsqueeze(1), s = sin.unsqueeze(1);  // (B, 1, T, Dh)
  q = round(round(q * c) + round(rotate_half(q) * s));
  k = round(round(k * c) + round(rotate_half(k) * s));
  if (cache) std::tie(k, v) = cache->append(layer, k, v);
  if (kv_heads != heads) {
    // Grouped-query attention: each key/value head serves heads / kv_heads query heads (HF repeat_kv).
    const auto tk = k.size(2), groups = heads / kv_heads;
    k = k.unsqueeze(2).expand({b, kv_heads, groups, tk, head_dim}).reshape({b, heads, tk, head_dim});
    v = v.unsqueeze(2).expand({b, kv_heads, groups, tk, head_dim}).reshape({b, heads, tk, head_dim});
  }
  const double scale = 1.0 / std::sqrt(static_cast<double>(head_dim));
  at::Tensor out = emulate_bf16 ? emulated_attention(q, k, v, mask, scale, *this)
                                : compat::scaled_dot_product_attention(q, k, v, mask, /*causal=*/true, scale);
  return o_proj(out.transpose(1, 2).reshape({b, t, heads * head_dim}));
}

LlamaMlpImpl::LlamaMlpImpl(const LlamaConfig& c) {
  gate_proj = register_module("gate_proj", Projection(c.hidden_size, c.intermediate_size));
  up_proj = register_module("up_proj", Projection(c.hidden_size, c.intermediate_size));
  down_proj = register_module("down_proj", Projection(c.intermediate_size, c.hidden_size));
}

at::Tensor LlamaMlpImpl::forward(const at::Tensor& x) {
  return down_proj(round(round(at::silu(gate_proj(x))) * up_proj(x)));
}

LlamaDecoderLayerImpl::LlamaDecoderLayerImpl(const LlamaConfig& c) {
  self_attn = register_module("self_attn", LlamaAttention(c));
  mlp = register_module("mlp", LlamaMlp(c));
  input_layernorm = register_module("input_layernorm", RmsNorm(c.hidden_size, c.rms_norm_eps));
  post_attention_layernorm = register_module("post_attention_layernorm", RmsNorm(c.hidden_size, c.rms_norm_eps));
}

at::Tensor LlamaDecoderLayerImpl::forward(const at::Tensor& x, const at::Tensor& cos, const at::Tensor& sin,
                                          const at::Tensor& mask, KvCache* cache, std::int64_t layer) {
  at::Tensor h = round(x + self_attn(input_layernorm(x), cos, sin, mask, cache, layer));
  return round(h + mlp(post_attention_layernorm(h)));
}

LlamaModelImpl::LlamaModelImpl(const LlamaConfig& c) : config(c) {
  c.validate();
  auto options = torch::nn::EmbeddingOptions(c.vocab_size, c.hidden_size);
  // HF builds nn.Embedding(vocab, hidden, padding_idx=pad_token_id): the pad row gets no gradient.
  options.padding_idx(c.pad_token_id);
  embed_tokens = register_module("embed_tokens", torch::nn::Embedding(options));
  layers = register_module("layers", torch::nn::ModuleList());
  for (std::int64_t i = 0; i < c.num_hidden_layers; ++i) layers->push_back(LlamaDecoderLayer(c));
  norm = register_module("norm", RmsNorm(c.hidden_size, c.rms_norm_eps));
}

at::Tensor LlamaModelImpl::forward(const at::Tensor& embeds, const at::Tensor& attention_mask, KvCache* cache) {
  RAGRUSS_CHECK(embeds.dim() == 3 && embeds.size(2) == config.hidden_size,
                "LLaMA input embeddings must be (B, T, " << config.hidden_size << "), got " << embeds.sizes());
  const auto b = embeds.size(0), t = embeds.size(1);
  const auto device = embeds.device();
  RAGRUSS_CHECK(t > 0, "LLaMA forward: empty sequence");
  at::Tensor mask_step;
  if (attention_mask.defined()) {
    RAGRUSS_CHECK(attention_mask.dim() == 2 && attention_mask.size(0) == b && attention_mask.size(1) == t,
                  "attention mask must be (B, T) = (" << b << ", " << t << "), got " << attention_mask.sizes());
    mask_step = attention_mask.to(device, at::kLong);
  } else {
    mask_step = at::ones({b, t}, at::TensorOptions().dtype(at::kLong).device(device));
  }
  const std::int64_t past = cache ? cache->length() : 0;
  RAGRUSS_CHECK(
      past + t <= config.max_position_embeddings,
      "sequence of " << past + t << " positions exceeds max_position_embeddings " << config.max_position_embeddings);
  at::Tensor full_mask = (cache && !cache->empty()) ? at::cat({cache->mask(), mask_step}, 1) : mask_step;
  RAGRUSS_CHECK(full_mask.size(0) == b, "KV cache batch " << full_mask.size(0) << " vs input batch " << b);

  // Positions count real tokens only (as HF generate: cumsum(mask) - 1), so left padding is invisible.
  at::Tensor positions = (full_mask.cumsum(1) - 1).clamp_min(0).narrow(1, past, t).to(at::kFloat);  // (B, T)
  const auto dh = config.head_dim();
  at::Tensor inv_freq =
      1.0 / at::pow(config.rope_theta,
                    at::arange(0, dh, 2, at::TensorOptions().dtype(at::kLong).device(device)).to(at::kFloat) /
                        static_cast<double>(dh));
  at::Tensor freqs = positions.unsqueeze(-1) * inv_freq;  // (B, T, Dh/2)
  at::Tensor emb = at::cat({freqs, freqs}, -1);
  at::Tensor cos = round(emb.cos().to(embeds.scalar_type())), sin = round(emb.sin().to(embeds.scalar_type()));

  // Padding keys get the lowest finite value (not -inf), so fully padded query rows stay finite.
  at::Tensor additive;
  if (!(full_mask == 1).all().item<bool>()) {
    additive = (1 - full_mask).to(at::kFloat).mul(std::numeric_limits<float>::lowest()).view({b, 1, 1, -1});
  }
  if (cache) cache->append_mask(mask_step);
  at::Tensor h = round(embeds);  // spliced-in embeddings (visual tokens) arrive unrounded
  for (std::int64_t i = 0; i < static_cast<std::int64_t>(layers->size()); ++i)
    h = layers[i]->as<LlamaDecoderLayer>()->forward(h, cos, sin, additive, cache, i);
  if (cache) cache->advance(t);
  return norm(h);
}

LlamaForCausalLMImpl::LlamaForCausalLMImpl(const LlamaConfig& c) {
  model = register_module("model", LlamaModel(c));
  if (!c.tie_word_embeddings) lm_head = register_module("lm_head", Projection(c.hidden_size, c.vocab_size));
}

at::Tensor LlamaForCausalLMImpl::embed(const at::Tensor& input_ids) {
  RAGRUSS_CHECK(input_ids.scalar_type() == at::kLong, "token ids must be int64, got " << input_ids.scalar_type());
  if (input_ids.numel() > 0) {
    const auto lo = input_ids.min().item<std::int64_t>(), hi = input_ids.max().item<std::int64_t>();
    RAGRUSS_CHECK(lo >= 0 && hi < config().vocab_size,
                  "token id out of range [0, " << config().vocab_size << "): min " << lo << ", max " << hi);
  }
  return model->embed_tokens(input_ids.to(device()));
}

at::Tensor LlamaForCausalLMImpl::hidden(const at::Tensor& inputs_embeds, const at::Tensor& attention_mask,
                                        KvCache* cache) {
  return model->forward(inputs_embeds, attention_mask, cache);
}

at::Tensor LlamaForCausalLMImpl::logits_from_hidden(const at::Tensor& h) {
  at::Tensor out = lm_head.is_empty() ? model->round(torch::linear(h, model->embed_tokens->weight)) : lm_head(h);
  return out.to(at::kFloat);
}

at::Tensor LlamaForCausalLMImpl::forward_embeds(const at::Tensor& inputs_embeds, const at::Tensor& attention_mask,
                                                KvCache* cache) {
  return logits_from_hidden(hidden(inputs_embeds, attention_mask, cache));
}

at::Tensor LlamaForCausalLMImpl::forward(const at::Tensor& input_ids, const at::Tensor& attention_mask,
                                         KvCache* cache) {
  RAGRUSS_CHECK(input_ids.dim() == 2, "token ids must be (B, T), got " << input_ids.sizes());
  return forward_embeds(embed(input_ids), attention_mask, cache);
}

at::ScalarType LlamaForCausalLMImpl::dtype() const { return model->norm->weight.scalar_type(); }

void LlamaForCausalLMImpl::set_precision(Precision precision) {
  torch::NoGradGuard no_grad;
  switch (precision) {
    case Precision::fp32:
      to(at::kFloat);
      break;
    case Precision::bf16_native:
      to(at::kBFloat16);
      break;
    case Precision::bf16_emulated:
      for (auto& t : parameters()) t.set_data(round_to_bf16(t.detach().to(at::kFloat)));
      break;
  }
  const bool emulate = precision == Precision::bf16_emulated;
  for (const auto& m : modules(/*include_self=*/false))
    if (auto* e = dynamic_cast<Bf16Emulation*>(m.get())) e->emulate_bf16 = emulate;
  precision_ = precision;
}

std::string LlamaForCausalLMImpl::precision_description() const { return precision_name(precision_); }
at::Device LlamaForCausalLMImpl::device() const { return model->norm->weight.device(); }

// ---- construction and loading -------------------------------------------------------------------
LlamaForCausalLM make_llama(const LlamaConfig& config, std::uint64_t seed, const LlamaLoadOptions& options) {
  const Precision precision = resolve_precision(options);
  LlamaForCausalLM model(config);
  at::Generator gen = at::detail::createCPUGenerator(seed);
  {
    torch::NoGradGuard no_grad;
    for (auto& p : model->named_parameters()) {
      if (p.key().find("norm") != std::string::npos) continue;  // RMSNorm weights stay 1
      p.value().normal_(0.0, 0.02, gen);
    }
    model->model->embed_tokens->weight[config.pad_token_id].zero_();
  }
  model->set_precision(precision);
  model->to(torch::Device(options.device));
  return model;
}

LlamaForCausalLM load_llama(const std::filesystem::path& dir, const LlamaLoadOptions& options) {
  return with_context("loading LLaMA from " + dir.string(), [&] {
    const Precision precision = resolve_precision(options);
    // Emulated bf16 loads fp32 and rounds; native loads bf16 directly.
    const auto dtype = precision == Precision::bf16_native ? at::kBFloat16 : at::kFloat;
    checkpoint::HfFolder folder = checkpoint::open_hf_folder(dir);
    LlamaConfig config = config_from_hf_json(folder.config, (dir / "config.json").string());
    LlamaForCausalLM model(config);
    model->to(dtype);
    checkpoint::HfLoadOptions load;
    load.skip_suffixes = {"rotary_emb.inv_freq"};  // recomputed from rope_theta
    load.dtype = dtype;
    checkpoint::TensorMap tensors = checkpoint::load_hf_weights(folder, load);
    if (config.tie_word_embeddings) tensors.erase("lm_head.weight");  // some tied checkpoints store the copy
    checkpoint::load_into(*model, tensors);
    model->set_precision(precision);
    model->to(torch::Device(options.device));
    model->eval();
    return model;
  });
}

at::Tensor causal_lm_loss(const at::Tensor& logits, const at::Tensor& labels) {
  RAGRUSS_CHECK(
      logits.dim() == 3 && labels.dim() == 2 && logits.size(0) == labels.size(0) && logits.size(1) == labels.size(1),
      "causal LM loss: logits (B, T, V) and labels (B, T) disagree: " << logits.sizes() << " vs " << labels.sizes());
  const auto t = logits.size(1), v = logits.size(2);
  at::Tensor shifted_logits = logits.narrow(1, 0, t - 1).reshape({-1, v});
  at::Tensor shifted_labels = labels.narrow(1, 1, t - 1).reshape({-1}).to(logits.device());
  return at::cross_entropy_loss(shifted_logits.to(at::kFloat), shifted_labels, {}, at::Reduction::Mean, kIgnoreIndex);
}

}  // namespace ragruss::llm
