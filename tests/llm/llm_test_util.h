#pragma once
// Small helpers shared by the llm tests.
#include <torch/torch.h>

#include "ragruss/llm/llama.h"

namespace ragruss::llm::test {

// A tiny random LLaMA (fast): GQA when kv_heads < heads.
inline LlamaConfig tiny_config(std::int64_t kv_heads = 2, bool tied = false) {
  LlamaConfig c;
  c.vocab_size = 97;
  c.hidden_size = 32;
  c.intermediate_size = 48;
  c.num_hidden_layers = 2;
  c.num_attention_heads = 4;
  c.num_key_value_heads = kv_heads;
  c.rms_norm_eps = 1e-5;
  c.max_position_embeddings = 64;
  c.tie_word_embeddings = tied;
  return c;
}

inline double max_abs_diff(const at::Tensor& a, const at::Tensor& b) {
  return (a.to(at::kDouble) - b.to(at::kDouble)).abs().max().item<double>();
}

}  // namespace ragruss::llm::test
