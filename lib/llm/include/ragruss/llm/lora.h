#pragma once
// LoRA adapters on the LLaMA projections, saved and loaded in the PEFT layout:
//   <dir>/adapter_config.json        peft_type LORA, r, lora_alpha, lora_dropout, target_modules, ...
//   <dir>/adapter_model.safetensors  "base_model.model.model.layers.0.self_attn.q_proj.lora_A.weight" (r, in),
//                                    "... .lora_B.weight" (out, r); PEFT's adapter name ("default") is
//                                    not part of saved keys. modules_to_save are stored under
//                                    "base_model.model.<parameter name>".
// Adapted projection: y = x W^T + (alpha / r) * B A dropout(x); B starts at zero, so a fresh adapter
// leaves the model unchanged.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "ragruss/core/config.h"
#include "ragruss/llm/llama.h"

namespace ragruss::llm {

struct LoraOptions {
  std::int64_t r = 8;     // adapter rank, >= 1
  double alpha = 16.0;    // lora_alpha; scaling = alpha / r
  double dropout = 0.05;  // lora_dropout on the adapter input, [0, 1)
  std::vector<std::string> target_modules = {"q_proj",    "k_proj",  "v_proj",   "o_proj",
                                             "gate_proj", "up_proj", "down_proj"};  // projection names
  // Parameters (name prefixes, e.g. "lm_head", "model.embed_tokens") that train in full alongside the
  // adapters (PEFT modules_to_save).
  std::vector<std::string> modules_to_save;
  std::uint64_t seed = 0;  // A initialisation and dropout masks
  template <class V>
  void fields(V& v) {
    v("r", r, config::at_least(1));
    v("alpha", alpha, config::positive());
    v("dropout", dropout, config::Range{0.0, 1.0, false, true});
    v("target_modules", target_modules);
    v("modules_to_save", modules_to_save);
    v("seed", seed);
  }
};

// Attaches adapters to every projection whose last name component is in target_modules (each one
// seeded from `seed` and its name), freezes everything else except modules_to_save. Throws when a
// target matches nothing. Returns the number of adapted projections.
std::int64_t apply_lora(LlamaForCausalLM& model, const LoraOptions& options);

// Reseeds every adapter's dropout stream from (seed, its index): call once per training step with a
// seed derived from the step, so masks depend on the step only.
void reseed_lora_dropout(LlamaForCausalLM& model, std::uint64_t seed);

// Adapter tensors (and modules_to_save) under PEFT key names, as saved.
std::map<std::string, at::Tensor> lora_state(LlamaForCausalLM& model, const LoraOptions& options);

// Writes adapter_config.json and adapter_model.safetensors into `dir` (created; files atomic).
void save_lora(LlamaForCausalLM& model, const LoraOptions& options, const std::filesystem::path& dir,
               const std::string& base_model_name_or_path);
// Reads adapter_config.json (peft_type LORA, bias none, fan_in_fan_out false), attaches adapters and
// loads their tensors; every key must match and shapes agree. Returns the options read.
LoraOptions load_lora(LlamaForCausalLM& model, const std::filesystem::path& dir);
// Reads only adapter_config.json.
LoraOptions read_lora_config(const std::filesystem::path& dir);

// W += scaling * B A in every adapted projection; the adapters are removed. Returns how many.
std::int64_t merge_lora(LlamaForCausalLM& model);
// A Hugging Face folder: config.json + model.safetensors (HF key names, the model's dtype). Adapters
// must be merged first.
void export_hf_folder(LlamaForCausalLM& model, const std::filesystem::path& dir);

}  // namespace ragruss::llm
