#pragma once
// Autoregressive generation: greedy or temperature / top-p sampling, stop tokens, batched prefill,
// with the KV cache (one token per decode step) or without it (recomputes the whole sequence every
// step; slow, for verifying the cache).
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "ragruss/core/config.h"
#include "ragruss/llm/llama.h"

namespace ragruss::llm {

struct GenerateOptions {
  std::int64_t max_new_tokens = 64;          // tokens generated per sequence, >= 0
  double temperature = 0.0;                  // 0 = greedy (argmax); > 0 samples from softmax(logits / T)
  double top_p = 1.0;                        // nucleus: smallest set of tokens with mass >= top_p, (0, 1]
  std::uint64_t seed = 0;                    // sampling generator seed (same seed, same tokens)
  bool use_cache = true;                     // false: recompute the full sequence every step
  std::int64_t cache_capacity = 0;           // > 0: preallocate prompt + max_new_tokens positions
  bool stop_at_eos = true;                   // the model config's eos_token_id ends a sequence
  std::vector<std::int64_t> stop_token_ids;  // further ids that end a sequence (emitted, then stop)
  bool keep_prompt_logits = false;           // also return the prompt's (B, T, V) logits

  template <class V>
  void fields(V& v) {
    v("max_new_tokens", max_new_tokens, config::at_least(0));
    v("temperature", temperature, config::non_negative());
    v("top_p", top_p, config::Range{0.0, 1.0, true, false});
    v("seed", seed);
    v("use_cache", use_cache);
    v("cache_capacity", cache_capacity, config::at_least(0));
    v("stop_at_eos", stop_at_eos);
    v("stop_token_ids", stop_token_ids);
    v("keep_prompt_logits", keep_prompt_logits);
  }
};

struct GenerateResult {
  // Per sequence, the generated ids (the stop token included when one ended it).
  std::vector<std::vector<std::int64_t>> new_tokens;
  // (B, T + steps) int64: prompt then generated ids (only the generated ones when generating from
  // embeddings); pad_token_id after a sequence stopped.
  at::Tensor sequences;
  // (B, T, V) float32 logits of the prompt (from the prefill) when keep_prompt_logits.
  at::Tensor prompt_logits;
};

// prompt_ids (B, T) int64; attention_mask (B, T) (1 real, 0 padding; left padding for batched
// prompts of different lengths) or undefined. Runs in inference mode on the model's device.
GenerateResult generate(LlamaForCausalLM& model, const at::Tensor& prompt_ids, const at::Tensor& attention_mask,
                        const GenerateOptions& options);

// The same from prompt embeddings (B, T, D) (text with visual tokens spliced in).
GenerateResult generate_from_embeds(LlamaForCausalLM& model, const at::Tensor& prompt_embeds,
                                    const at::Tensor& attention_mask, const GenerateOptions& options);

// Left-pads token lists to one (B, T) int64 batch with its (B, T) mask, as batched prefill wants.
std::pair<at::Tensor, at::Tensor> left_pad(const std::vector<std::vector<std::int64_t>>& sequences,
                                           std::int64_t pad_token_id);

// One next-token choice from (B, V) float32 logits: greedy when temperature == 0, else sampled
// from the top-p nucleus of softmax(logits / temperature) with `generator` (a CPU generator).
at::Tensor choose_next_tokens(const at::Tensor& logits, double temperature, double top_p, at::Generator& generator);

// Token ids written "1,2,3" (`ragruss generate --ids`); throws Error naming the item that is not an
// integer, or for none.
std::vector<std::int64_t> parse_token_ids(const std::string& text);

// A prompt's logits (1, T, V) as `ragruss generate --dump-logits` writes them: safetensors, tensor
// "logits" (the model's dtype: float32 unless native bf16), metadata format = kPromptLogitsFormat, format_version
// (decimal), model (its folder). `out` must end in .safetensors; its folder is created; written atomically.
inline constexpr const char* kPromptLogitsFormat = "ragruss.prompt_logits";
inline constexpr int kPromptLogitsFormatVersion = 1;
void write_prompt_logits(const std::filesystem::path& out, const at::Tensor& logits,
                         const std::filesystem::path& model_dir);

}  // namespace ragruss::llm
