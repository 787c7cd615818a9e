#include "ragruss/rag/retriever.h"

#include <torch/torch.h>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"

namespace ragruss::rag {

template <class V>
void ResMlpOptions::fields(V& v) {
  v("input_dim", input_dim, config::between(0, 1 << 20));
  v("hidden_dim", hidden_dim, config::between(8, 16384));
  v("blocks", blocks, config::between(0, 64));
  v("output_dim", output_dim, config::between(2, 16384));
  v("dropout", dropout, config::Range{0.0, 1.0, false, true});
  v("normalize_output", normalize_output);
  v("standardize_input", standardize_input);
}
template void ResMlpOptions::fields(config::detail::Reader&);
template void ResMlpOptions::fields(config::detail::Writer&);

ResBlockImpl::ResBlockImpl(int width, double dropout) {
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({width})));
  fc1 = register_module("fc1", torch::nn::Linear(width, width));
  fc2 = register_module("fc2", torch::nn::Linear(width, width));
  drop = register_module("drop", torch::nn::Dropout(dropout));
}

at::Tensor ResBlockImpl::forward(const at::Tensor& x) { return x + drop(fc2(torch::gelu(fc1(norm(x))))); }

ResMlpImpl::ResMlpImpl(const ResMlpOptions& options) : options_(options) {
  RAGRUSS_CHECK(options.input_dim > 0,
                "retriever model.input_dim is "
                    << options.input_dim << ": unresolved (0 is resolved from the training inputs by train_retriever)");
  input = register_module("input", torch::nn::Linear(options.input_dim, options.hidden_dim));
  blocks = register_module("blocks", torch::nn::ModuleList());
  for (int i = 0; i < options.blocks; ++i) blocks->push_back(ResBlock(options.hidden_dim, options.dropout));
  output = register_module("output", torch::nn::Linear(options.hidden_dim, options.output_dim));
  if (options.standardize_input) {
    input_mean = register_buffer("input_mean", torch::zeros({options.input_dim}));
    input_std = register_buffer("input_std", torch::ones({options.input_dim}));
  }
}

void ResMlpImpl::set_input_statistics(const at::Tensor& inputs) {
  if (!options_.standardize_input) return;
  RAGRUSS_CHECK(
      inputs.dim() == 2 && inputs.size(1) == options_.input_dim && inputs.size(0) > 0,
      "retriever input statistics: expected (N > 0, " << options_.input_dim << ") inputs, got " << inputs.sizes());
  torch::NoGradGuard no_grad;
  const at::Tensor x = inputs.to(torch::kDouble);
  const at::Tensor sd = x.std(0, /*unbiased=*/false);
  input_mean.copy_(x.mean(0));
  input_std.copy_(torch::where(sd > 1e-8, sd, torch::ones_like(sd)));
}

at::Tensor ResMlpImpl::forward(const at::Tensor& x) {
  RAGRUSS_CHECK(x.dim() == 2 && x.size(1) == options_.input_dim,
                "retriever input has shape " << x.sizes() << ", expected (B, " << options_.input_dim << ")");
  at::Tensor h = input(options_.standardize_input ? (x - input_mean) / input_std : x);
  for (const auto& b : *blocks) h = b->as<ResBlock>()->forward(h);
  h = output(torch::gelu(h));
  return options_.normalize_output
             ? torch::nn::functional::normalize(h, torch::nn::functional::NormalizeFuncOptions().dim(1))
             : h;
}

at::Tensor retriever_input(const at::Tensor& cls_last, const at::Tensor& cls_first, const at::Tensor& prev_stage,
                           const at::Tensor& stage_embeddings) {
  RAGRUSS_CHECK(cls_last.sizes() == cls_first.sizes(), "retriever_input: CLS shapes differ");
  RAGRUSS_CHECK(prev_stage.dim() == 1 && prev_stage.size(0) == cls_last.size(0), "retriever_input: prev_stage shape");
  return torch::cat({cls_last, cls_first, stage_embeddings.index_select(0, prev_stage)}, 1);
}

at::Tensor triplet_loss(const at::Tensor& anchor, const at::Tensor& positive, const at::Tensor& negative,
                        double margin) {
  const at::Tensor d_ap = (anchor - positive).pow(2).sum(1).clamp_min(1e-12).sqrt();
  const at::Tensor d_an = (anchor - negative).pow(2).sum(1).clamp_min(1e-12).sqrt();
  return torch::relu(d_ap - d_an + margin).mean();
}

at::Tensor mined_triplet_loss(const at::Tensor& emb, const at::Tensor& stages, const at::Tensor& subjects,
                              double margin, const std::string& mode) {
  RAGRUSS_CHECK(mode == "batch_hard" || mode == "semi_hard",
                "unknown mining mode \"" << mode << "\" (batch_hard or semi_hard)");
  const at::Tensor dist = torch::cdist(emb, emb);  // (B, B)
  const at::Tensor same_stage = stages.unsqueeze(0) == stages.unsqueeze(1);
  const at::Tensor same_subject = subjects.unsqueeze(0) == subjects.unsqueeze(1);
  const at::Tensor pos_mask = same_stage & ~same_subject;
  const at::Tensor neg_mask = ~same_stage;
  const float inf = std::numeric_limits<float>::infinity();
  const at::Tensor hardest_pos = dist.masked_fill(~pos_mask, -inf).amax(1);  // farthest positive
  at::Tensor neg_dist = dist.masked_fill(~neg_mask, inf);
  at::Tensor chosen_neg;
  if (mode == "batch_hard") {
    chosen_neg = neg_dist.amin(1);
  } else {
    const at::Tensor farther = neg_dist.masked_fill(neg_dist <= hardest_pos.unsqueeze(1), inf).amin(1);
    chosen_neg = torch::where(torch::isinf(farther), neg_dist.amin(1), farther);
  }
  const at::Tensor valid = pos_mask.any(1) & neg_mask.any(1);
  if (!valid.any().item<bool>()) return torch::zeros({}, emb.options()) * emb.sum();
  const at::Tensor losses = torch::relu(hardest_pos - chosen_neg + margin);
  return losses.masked_select(valid).mean();
}

}  // namespace ragruss::rag
