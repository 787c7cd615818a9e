#pragma once
// libtorch version differences, hidden behind small functions. Debian ships 1.13; users may build
// against 2.x (CPU or CUDA). Nothing outside this header tests TORCH_VERSION_*.
#include <torch/torch.h>
#include <torch/version.h>

namespace ragruss::compat {

inline constexpr bool kTorch2 = TORCH_VERSION_MAJOR >= 2;

// softmax(q k^T * scale + mask) v for (B, H, T, D) tensors. `mask` is additive (broadcastable to
// (B, H, Tq, Tk)) or undefined; `causal` adds an upper-triangular -inf mask aligned to the end
// (query i attends keys <= i + Tk - Tq).
inline at::Tensor scaled_dot_product_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                               const at::Tensor& mask, bool causal, double scale) {
  const auto tq = q.size(-2), tk = k.size(-2);
  at::Tensor scores = at::matmul(q, k.transpose(-2, -1)) * scale;
  if (causal && tq > 1) {
    auto upper = torch::ones({tq, tk}, torch::TensorOptions().dtype(torch::kBool).device(q.device())).triu(tk - tq + 1);
    scores = scores.masked_fill(upper, -std::numeric_limits<float>::infinity());
  }
  if (mask.defined()) scores = scores + mask;
  // Softmax in fp32 for stability, then back to the input dtype.
  at::Tensor probs = at::softmax(scores.to(at::kFloat), -1).to(q.scalar_type());
  return at::matmul(probs, v);
}

}  // namespace ragruss::compat
