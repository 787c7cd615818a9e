#include "ragruss/vision/clip_vision.h"

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>

#include "ragruss/compat/torch.h"
#include "ragruss/core/error.h"

namespace ragruss::vision {

namespace {

// A matmul operand for weight `w` under `mode`: cast to the weight's dtype, or rounded to bf16 and
// kept fp32 when bf16 is emulated.
torch::Tensor operand(const torch::Tensor& x, const torch::Tensor& w, const ComputeMode& mode) {
  if (mode.round_bf16()) return x.to(torch::kBFloat16).to(torch::kFloat);
  return x.scalar_type() == w.scalar_type() ? x : x.to(w.scalar_type());
}

torch::Tensor project(const torch::Tensor& x, const torch::nn::Linear& l, const ComputeMode& mode) {
  return at::linear(operand(x, l->weight, mode), l->weight, l->bias);
}

torch::nn::LayerNorm make_norm(const VisionConfig& c) {
  return torch::nn::LayerNorm(torch::nn::LayerNormOptions({c.hidden_size}).eps(c.layer_norm_eps));
}

}  // namespace

// ---- embeddings ------------------------------------------------------------------------------

ClipVisionEmbeddingsImpl::ClipVisionEmbeddingsImpl(const VisionConfig& config) : config_(config) {
  class_embedding = register_parameter("class_embedding", torch::randn({config.hidden_size}));
  patch_embedding = register_module(
      "patch_embedding",
      torch::nn::Conv2d(torch::nn::Conv2dOptions(config.num_channels, config.hidden_size, config.patch_size)
                            .stride(config.patch_size)
                            .bias(false)));
  position_embedding =
      register_module("position_embedding", torch::nn::Embedding(config.num_tokens(), config.hidden_size));
}

torch::Tensor ClipVisionEmbeddingsImpl::forward(const torch::Tensor& pixels, const ComputeMode& mode) {
  const int64_t c = config_.num_channels, s = config_.image_size, p = config_.patch_size, g = config_.grid();
  const int64_t d = config_.hidden_size;
  RAGRUSS_CHECK(
      pixels.dim() == 4 && pixels.size(1) == c && pixels.size(2) == s && pixels.size(3) == s,
      "vision encoder: expected pixels of shape (B, " << c << ", " << s << ", " << s << "), got " << pixels.sizes());
  const int64_t b = pixels.size(0);
  // The stride-p convolution as one matmul over flattened patches, (B, P, C*p*p) in (c, y, x) order,
  // which is the conv weight's layout. Pixels beyond g*p are ignored, as by the convolution.
  torch::Tensor x = pixels;
  if (g * p != s) x = x.narrow(2, 0, g * p).narrow(3, 0, g * p);
  x = x.reshape({b, c, g, p, g, p}).permute({0, 2, 4, 1, 3, 5}).reshape({b, g * g, c * p * p});
  const torch::Tensor& w = patch_embedding->weight;
  torch::Tensor patches = at::linear(operand(x, w, mode), w.reshape({d, c * p * p}));  // (B, P, D)
  torch::Tensor cls = class_embedding.to(torch::kFloat).view({1, 1, d}).expand({b, 1, d});
  return torch::cat({cls, patches.to(torch::kFloat)}, 1) + position_embedding->weight;
}

// ---- attention -------------------------------------------------------------------------------

ClipAttentionImpl::ClipAttentionImpl(const VisionConfig& config)
    : heads_(config.num_attention_heads),
      head_dim_(config.hidden_size / config.num_attention_heads),
      scale_(1.0 / std::sqrt(static_cast<double>(config.hidden_size / config.num_attention_heads))) {
  const int64_t d = config.hidden_size;
  q_proj = register_module("q_proj", torch::nn::Linear(d, d));
  k_proj = register_module("k_proj", torch::nn::Linear(d, d));
  v_proj = register_module("v_proj", torch::nn::Linear(d, d));
  out_proj = register_module("out_proj", torch::nn::Linear(d, d));
}

torch::Tensor ClipAttentionImpl::forward(const torch::Tensor& x, const ComputeMode& mode) {
  const int64_t b = x.size(0), t = x.size(1), d = x.size(2);
  // One rounding/cast of the input serves all three projections.
  const torch::Tensor xin = operand(x, q_proj->weight, mode);
  auto heads = [&](const torch::nn::Linear& l) {
    return at::linear(xin, l->weight, l->bias).view({b, t, heads_, head_dim_}).transpose(1, 2);  // (B, H, T, hd)
  };
  torch::Tensor q = heads(q_proj), k = heads(k_proj), v = heads(v_proj);
  torch::Tensor a = compat::scaled_dot_product_attention(q, k, v, torch::Tensor(), false, scale_);  // (B, H, T, hd)
  a = a.transpose(1, 2).reshape({b, t, d});
  return project(a, out_proj, mode);
}

// ---- MLP -------------------------------------------------------------------------------------

ClipMlpImpl::ClipMlpImpl(const VisionConfig& config) : activation_(config.hidden_act) {
  config.validate();
  fc1 = register_module("fc1", torch::nn::Linear(config.hidden_size, config.intermediate_size));
  fc2 = register_module("fc2", torch::nn::Linear(config.intermediate_size, config.hidden_size));
}

torch::Tensor ClipMlpImpl::forward(const torch::Tensor& x, const ComputeMode& mode) {
  torch::Tensor h = project(x, fc1, mode);
  if (activation_ == "quick_gelu") {
    // x * sigmoid(1.702 x), as transformers' QuickGELUActivation.
    h = h * torch::sigmoid(h * 1.702);
  } else if (activation_ == "gelu") {
    h = at::gelu(h);
  } else if (activation_ == "gelu_new" || activation_ == "gelu_pytorch_tanh") {
    h = at::gelu(h, "tanh");
  } else if (activation_ == "relu") {
    h = at::relu(h);
  } else {
    RAGRUSS_FAIL("vision encoder: unsupported hidden_act \"" << activation_ << "\"");
  }
  return project(h, fc2, mode);
}

// ---- encoder ---------------------------------------------------------------------------------

ClipEncoderLayerImpl::ClipEncoderLayerImpl(const VisionConfig& config) {
  self_attn = register_module("self_attn", ClipAttention(config));
  layer_norm1 = register_module("layer_norm1", make_norm(config));
  mlp = register_module("mlp", ClipMlp(config));
  layer_norm2 = register_module("layer_norm2", make_norm(config));
}

torch::Tensor ClipEncoderLayerImpl::forward(const torch::Tensor& h, const ComputeMode& mode) {
  // Not in place: under autograd the LayerNorm keeps its input for backward.
  torch::Tensor out = h + self_attn->forward(layer_norm1->forward(h), mode);
  return out + mlp->forward(layer_norm2->forward(out), mode);
}

ClipEncoderImpl::ClipEncoderImpl(const VisionConfig& config) {
  layers = register_module("layers", torch::nn::ModuleList());
  for (int i = 0; i < config.num_hidden_layers; ++i) layers->push_back(ClipEncoderLayer(config));
}

// ---- transformer -----------------------------------------------------------------------------

ClipVisionTransformerImpl::ClipVisionTransformerImpl(const VisionConfig& config) : config_(config) {
  config_.validate();
  embeddings = register_module("embeddings", ClipVisionEmbeddings(config_));
  pre_layrnorm = register_module("pre_layrnorm", make_norm(config_));
  encoder = register_module("encoder", ClipEncoder(config_));
  post_layernorm = register_module("post_layernorm", make_norm(config_));
  for (const auto& m : *encoder->layers) layer_list_.emplace_back(std::dynamic_pointer_cast<ClipEncoderLayerImpl>(m));
}

int ClipVisionTransformerImpl::resolve_layer(int layer) const {
  const int count = config_.num_hidden_layers + 1;  // hidden_states has L + 1 entries
  const int index = layer < 0 ? count + layer : layer;
  RAGRUSS_CHECK(index >= 0 && index < count, "vision encoder: layer " << layer << " is out of range: hidden states are "
                                                                      << -count << " .. " << count - 1 << " for "
                                                                      << config_.num_hidden_layers << " layers");
  return index;
}

torch::Tensor ClipVisionTransformerImpl::hidden_state(const torch::Tensor& pixels, int layer) {
  const int index = resolve_layer(layer);
  torch::Tensor h = pre_layrnorm->forward(embeddings->forward(pixels.to(torch::kFloat), mode_));
  for (int i = 0; i < index; ++i) h = layer_list_[static_cast<std::size_t>(i)]->forward(h, mode_);
  return h;
}

torch::Tensor ClipVisionTransformerImpl::pooled(const torch::Tensor& last_hidden_state) {
  return post_layernorm->forward(last_hidden_state.select(1, 0).to(torch::kFloat));
}

void ClipVisionTransformerImpl::set_precision(Precision precision) {
  torch::NoGradGuard no_grad;
  auto convert = [&](torch::Tensor& t) {
    if (!t.defined()) return;
    switch (precision) {
      case Precision::fp32:
        t.set_data(t.to(torch::kFloat));
        break;
      case Precision::bf16_native:
        t.set_data(t.to(torch::kBFloat16));
        break;
      case Precision::bf16_emulated:
        t.set_data(t.to(torch::kBFloat16).to(torch::kFloat));
        break;
    }
  };
  convert(embeddings->patch_embedding->weight);
  for (auto& layer : layer_list_) {
    for (torch::nn::Linear* l : {&layer->self_attn->q_proj, &layer->self_attn->k_proj, &layer->self_attn->v_proj,
                                 &layer->self_attn->out_proj, &layer->mlp->fc1, &layer->mlp->fc2}) {
      convert((*l)->weight);
      convert((*l)->bias);
    }
  }
  mode_.precision = precision;
}

void ClipVisionTransformerImpl::init_random(std::uint64_t seed, double init_std) {
  torch::NoGradGuard no_grad;
  at::Generator gen = at::detail::createCPUGenerator(seed);
  for (auto& item : named_parameters()) {
    const std::string& name = item.key();
    torch::Tensor& p = item.value();
    const bool is_norm = name.find("layer_norm") != std::string::npos || name.find("layrnorm") != std::string::npos ||
                         name.find("layernorm") != std::string::npos;
    const bool is_bias = name.size() >= 5 && name.compare(name.size() - 5, 5, ".bias") == 0;
    if (is_bias) {
      p.zero_();
    } else if (is_norm) {
      p.fill_(1.0);
    } else if (name == "embeddings.class_embedding") {
      p.normal_(0.0, 1.0 / std::sqrt(static_cast<double>(config_.hidden_size)), gen);
    } else {
      p.normal_(0.0, init_std, gen);
    }
  }
}

void load_resized_patch_grid(ClipVisionTransformerImpl& to, const ClipVisionTransformerImpl& from) {
  namespace F = torch::nn::functional;
  const VisionConfig &a = from.config(), &b = to.config();
  RAGRUSS_CHECK(a.hidden_size == b.hidden_size && a.intermediate_size == b.intermediate_size &&
                    a.num_hidden_layers == b.num_hidden_layers && a.num_attention_heads == b.num_attention_heads &&
                    a.image_size == b.image_size && a.num_channels == b.num_channels && a.hidden_act == b.hidden_act &&
                    a.layer_norm_eps == b.layer_norm_eps,
                "resizing the patch grid: the two encoders differ in more than patch_size");
  RAGRUSS_CHECK(from.precision() == Precision::fp32 && to.precision() == Precision::fp32,
                "resizing the patch grid needs fp32 weights");
  torch::NoGradGuard no_grad;
  const auto src = from.named_parameters();
  for (auto& item : to.named_parameters()) {
    const torch::Tensor& s = src[item.key()];
    if (item.key() == "embeddings.patch_embedding.weight" || item.key() == "embeddings.position_embedding.weight")
      continue;
    item.value().copy_(s);
  }
  const int64_t d = b.hidden_size, c = b.num_channels, po = a.patch_size, pn = b.patch_size;
  // B (new patch -> old patch, bilinear) applied to every basis image of the new patch: (pn^2, po^2).
  const torch::Tensor basis = torch::eye(pn * pn).view({pn * pn, 1, pn, pn});
  const torch::Tensor resized =
      F::interpolate(
          basis,
          F::InterpolateFuncOptions().size(std::vector<int64_t>{po, po}).mode(torch::kBilinear).align_corners(false))
          .reshape({pn * pn, po * po});
  const torch::Tensor w_old = from.embeddings->patch_embedding->weight.reshape({d * c, po * po});
  to.embeddings->patch_embedding->weight.copy_(at::matmul(w_old, resized.t()).reshape({d, c, pn, pn}));
  // Position embeddings: CLS as is, the grid (g_old x g_old) interpolated to g_new x g_new.
  const torch::Tensor& pos = from.embeddings->position_embedding->weight;  // (1 + g^2, D)
  const int64_t go = a.grid(), gn = b.grid();
  const torch::Tensor grid = pos.narrow(0, 1, go * go).t().reshape({1, d, go, go});
  const torch::Tensor grid_new =
      F::interpolate(
          grid,
          F::InterpolateFuncOptions().size(std::vector<int64_t>{gn, gn}).mode(torch::kBilinear).align_corners(false))
          .reshape({d, gn * gn})
          .t();
  to.embeddings->position_embedding->weight.copy_(torch::cat({pos.narrow(0, 0, 1), grid_new}, 0));
}

}  // namespace ragruss::vision
