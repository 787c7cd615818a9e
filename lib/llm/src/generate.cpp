#include "ragruss/llm/generate.h"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <algorithm>
#include <sstream>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"

namespace ragruss::llm {

std::pair<at::Tensor, at::Tensor> left_pad(const std::vector<std::vector<std::int64_t>>& sequences,
                                           std::int64_t pad_token_id) {
  RAGRUSS_CHECK(!sequences.empty(), "left_pad: no sequences");
  std::size_t longest = 0;
  for (const auto& s : sequences) longest = std::max(longest, s.size());
  const auto b = static_cast<std::int64_t>(sequences.size()), t = static_cast<std::int64_t>(longest);
  at::Tensor ids = at::full({b, t}, pad_token_id, at::kLong);
  at::Tensor mask = at::zeros({b, t}, at::kLong);
  auto ids_a = ids.accessor<std::int64_t, 2>();
  auto mask_a = mask.accessor<std::int64_t, 2>();
  for (std::int64_t i = 0; i < b; ++i) {
    const auto& s = sequences[static_cast<std::size_t>(i)];
    const auto offset = t - static_cast<std::int64_t>(s.size());
    for (std::size_t j = 0; j < s.size(); ++j) {
      ids_a[i][offset + static_cast<std::int64_t>(j)] = s[j];
      mask_a[i][offset + static_cast<std::int64_t>(j)] = 1;
    }
  }
  return {ids, mask};
}

at::Tensor choose_next_tokens(const at::Tensor& logits, double temperature, double top_p, at::Generator& generator) {
  RAGRUSS_CHECK(logits.dim() == 2, "next-token logits must be (B, V), got " << logits.sizes());
  if (temperature <= 0.0) return logits.argmax(-1);
  // Sampling on the CPU with the seeded CPU generator: reproducible whatever the model's device.
  at::Tensor probs = at::softmax(logits.to(at::kCPU, at::kFloat) / temperature, -1);
  if (top_p < 1.0) {
    auto sorted = probs.sort(-1, /*descending=*/true);
    at::Tensor sorted_probs = std::get<0>(sorted), order = std::get<1>(sorted);
    // Drop a token when the mass before it already reaches top_p (the most likely one always stays).
    at::Tensor before = sorted_probs.cumsum(-1) - sorted_probs;
    sorted_probs = sorted_probs.masked_fill(before >= top_p, 0.0);
    probs = at::zeros_like(probs).scatter(-1, order, sorted_probs);
    probs = probs / probs.sum(-1, true);
  }
  return at::multinomial(probs, 1, /*replacement=*/false, generator).squeeze(-1).to(logits.device());
}

namespace {

// Shared by both entry points: prompt_embeds (B, T, D) in the model dtype; prompt_ids (B, T) or
// undefined (then `sequences` holds only the generated ids).
GenerateResult generate_core(LlamaForCausalLM& model, const at::Tensor& prompt_embeds, const at::Tensor& prompt_ids,
                             const at::Tensor& attention_mask, const GenerateOptions& options) {
  RAGRUSS_CHECK(options.max_new_tokens >= 0 && options.temperature >= 0 && options.top_p > 0 && options.top_p <= 1,
                "generate: max_new_tokens " << options.max_new_tokens << ", temperature " << options.temperature
                                            << ", top_p " << options.top_p << " out of range");
  const LlamaConfig& config = model->config();
  const auto device = model->device();
  const auto b = prompt_embeds.size(0), t = prompt_embeds.size(1);
  RAGRUSS_CHECK(t > 0, "generate: empty prompt");
  at::Tensor mask = attention_mask.defined() ? attention_mask.to(device, at::kLong)
                                             : at::ones({b, t}, at::TensorOptions().dtype(at::kLong).device(device));
  RAGRUSS_CHECK(mask.dim() == 2 && mask.size(0) == b && mask.size(1) == t,
                "attention mask must be (B, T) = (" << b << ", " << t << "), got " << mask.sizes());
  std::vector<std::int64_t> stops = options.stop_token_ids;
  if (options.stop_at_eos) stops.push_back(config.eos_token_id);
  at::Generator generator = at::detail::createCPUGenerator(options.seed);

  GenerateResult result;
  result.new_tokens.resize(static_cast<std::size_t>(b));
  std::vector<bool> done(static_cast<std::size_t>(b), false);
  const std::int64_t capacity =
      options.cache_capacity > 0 ? std::max(options.cache_capacity, t + options.max_new_tokens) : 0;
  KvCache cache = model->make_cache(capacity);
  KvCache* cache_ptr = options.use_cache ? &cache : nullptr;

  std::vector<at::Tensor> generated;  // (B, 1) int64 per step
  at::Tensor embeds = prompt_embeds, full_mask = mask;
  // Prefill; only the last position needs the (large) output projection unless logits are kept.
  at::Tensor h = model->hidden(prompt_embeds, mask, cache_ptr);
  if (options.keep_prompt_logits) result.prompt_logits = model->logits_from_hidden(h);
  at::Tensor next_logits = model->logits_from_hidden(h.narrow(1, t - 1, 1)).select(1, 0);
  for (std::int64_t step = 0; step < options.max_new_tokens; ++step) {
    at::Tensor next = choose_next_tokens(next_logits, options.temperature, options.top_p, generator).to(at::kCPU);
    std::vector<std::int64_t> chosen(static_cast<std::size_t>(b));
    for (std::int64_t i = 0; i < b; ++i) {
      const auto row = static_cast<std::size_t>(i);
      std::int64_t token = next[i].item<std::int64_t>();
      if (done[row]) {
        token = config.pad_token_id;
      } else {
        result.new_tokens[row].push_back(token);
        if (std::find(stops.begin(), stops.end(), token) != stops.end()) done[row] = true;
      }
      chosen[row] = token;
    }
    at::Tensor step_ids = at::tensor(chosen, at::kLong).view({b, 1}).to(device);
    generated.push_back(step_ids);
    if (step + 1 == options.max_new_tokens || std::all_of(done.begin(), done.end(), [](bool d) { return d; })) break;
    // Finished rows keep attending as real tokens (their outputs are discarded), as HF generate does.
    at::Tensor step_mask = at::ones({b, 1}, at::TensorOptions().dtype(at::kLong).device(device));
    at::Tensor step_embeds = model->embed(step_ids);
    if (options.use_cache) {
      h = model->hidden(step_embeds, step_mask, cache_ptr);
    } else {
      embeds = at::cat({embeds, step_embeds}, 1);
      full_mask = at::cat({full_mask, step_mask}, 1);
      h = model->hidden(embeds, full_mask, nullptr);
    }
    next_logits = model->logits_from_hidden(h.narrow(1, h.size(1) - 1, 1)).select(1, 0);
  }
  std::vector<at::Tensor> parts;
  if (prompt_ids.defined()) parts.push_back(prompt_ids.to(device, at::kLong));
  for (auto& g : generated) parts.push_back(g);
  result.sequences =
      parts.empty() ? at::empty({b, 0}, at::TensorOptions().dtype(at::kLong).device(device)) : at::cat(parts, 1);
  return result;
}

}  // namespace

GenerateResult generate(LlamaForCausalLM& model, const at::Tensor& prompt_ids, const at::Tensor& attention_mask,
                        const GenerateOptions& options) {
  RAGRUSS_CHECK(prompt_ids.dim() == 2 && prompt_ids.size(1) > 0,
                "prompt ids must be (B, T) with T > 0, got " << prompt_ids.sizes());
  c10::InferenceMode inference;
  return generate_core(model, model->embed(prompt_ids.to(at::kLong)), prompt_ids, attention_mask, options);
}

GenerateResult generate_from_embeds(LlamaForCausalLM& model, const at::Tensor& prompt_embeds,
                                    const at::Tensor& attention_mask, const GenerateOptions& options) {
  RAGRUSS_CHECK(prompt_embeds.dim() == 3, "prompt embeddings must be (B, T, D), got " << prompt_embeds.sizes());
  c10::InferenceMode inference;
  return generate_core(model, prompt_embeds.to(model->device(), model->dtype()), at::Tensor(), attention_mask, options);
}

std::vector<std::int64_t> parse_token_ids(const std::string& text) {
  std::vector<std::int64_t> ids;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    std::size_t used = 0;
    long long v = 0;
    try {
      v = std::stoll(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    RAGRUSS_CHECK(used == item.size() && !item.empty(), "\"" << item << "\" is not an integer (expected 1,2,3)");
    ids.push_back(v);
  }
  RAGRUSS_CHECK(!ids.empty(), "no token ids given");
  return ids;
}

void write_prompt_logits(const std::filesystem::path& out, const at::Tensor& logits,
                         const std::filesystem::path& model_dir) {
  RAGRUSS_CHECK(out.extension() == ".safetensors", out.string() << ": the file name must end in .safetensors");
  ensure_output_dir(folder_of(out));
  checkpoint::write_safetensors(out, {{"logits", logits.to(at::kCPU).contiguous()}},
                                {{"format", kPromptLogitsFormat},
                                 {"format_version", std::to_string(kPromptLogitsFormatVersion)},
                                 {"model", model_dir.string()}});
}

}  // namespace ragruss::llm
