// LLaMA speed on a ~134M-parameter config (hidden 768, 12 layers, 12 heads, SwiGLU 2048, vocab 32000,
// untied output; random weights), 2 threads: prefill tokens/s, and decode tokens/s at 512 tokens of
// context with the KV cache and without it (recomputing the whole sequence every step). Goal: cached
// decode >= 10x the recomputing decode. Rates use wall time ("Time"); "CPU" is the whole process's
// CPU time (both torch threads), so CPU / Time shows how much of the two cores the run got.
//
// Precisions (llama.h): fp32; bf16_emulated (bf16 values in fp32 tensors, fp32 GEMM: what `auto`
// picks on CPUs without AVX512); bf16_native (libtorch's bf16 kernels: fast only with AVX512/AMX or
// on CUDA; on an AVX2 CPU libtorch 1.13 runs them as a scalar loop). bf16_native is a SHORT run on
// such CPUs: its prefill and its recomputing decode use 64 tokens of context (marked ctx64_short in
// the name), one iteration each; its cached decode is at 512 tokens of context, the cache filled by
// the bf16_emulated prefill of the same weights (converted to bf16), 4 timed steps.
#include <benchmark/benchmark.h>
#include <c10/core/InferenceMode.h>
#include <torch/torch.h>

#include <map>
#include <string>

#include "ragruss/llm/llama.h"

namespace {

using ragruss::llm::KvCache;
using ragruss::llm::LlamaConfig;
using ragruss::llm::LlamaForCausalLM;

struct BenchOptions {
  std::int64_t context_tokens = 512;
  std::int64_t short_context_tokens = 64;  // bf16_native prefill / recompute on CPUs without fast bf16
  int threads = 2;
  std::int64_t cached_steps = 16;  // timed decode steps with the cache (context 512 -> 528)
  std::int64_t native_cached_steps = 4;
  std::int64_t recompute_steps = 2;  // timed decode steps without it
  std::int64_t prefill_repeats = 2;
};
const BenchOptions kOptions;

LlamaConfig bench_config() {
  LlamaConfig c;
  c.vocab_size = 32000;
  c.hidden_size = 768;
  c.intermediate_size = 2048;
  c.num_hidden_layers = 12;
  c.num_attention_heads = 12;
  c.num_key_value_heads = 12;
  c.max_position_embeddings = 1024;
  c.rms_norm_eps = 1e-5;
  return c;
}

// Models by precision name ("fp32", "bf16_emulated", "bf16_native"), all from the same seed: the
// bf16 ones hold the same rounded weights.
LlamaForCausalLM& model_for(const std::string& name) {
  static std::map<std::string, LlamaForCausalLM> models;
  auto it = models.find(name);
  if (it == models.end()) {
    ragruss::llm::LlamaLoadOptions o;
    if (name != "fp32") {
      o.precision = "bf16";
      o.bf16_matmul = name == "bf16_native" ? "native" : "emulated";
    }
    it = models.emplace(name, ragruss::llm::make_llama(bench_config(), 1, o)).first;
    it->second->eval();
  }
  return it->second;
}

at::Tensor prompt(std::int64_t tokens) {
  return torch::randint(3, 32000, {1, tokens}, at::TensorOptions().dtype(at::kLong));
}

// Final hidden states of the last position only through the output projection, as generation does.
at::Tensor last_logits(LlamaForCausalLM& m, const at::Tensor& ids, KvCache* cache) {
  at::Tensor h = m->hidden(m->embed(ids), {}, cache);
  return m->logits_from_hidden(h.narrow(1, h.size(1) - 1, 1));
}

void prefill(benchmark::State& state, std::string name, std::int64_t context) {
  c10::InferenceMode guard;
  auto& m = model_for(name);
  at::Tensor ids = prompt(context);
  for (auto _ : state) benchmark::DoNotOptimize(last_logits(m, ids, nullptr));
  state.counters["context"] = static_cast<double>(context);
  state.counters["tokens_per_s"] =
      benchmark::Counter(static_cast<double>(context), benchmark::Counter::kIsIterationInvariantRate);
}

void decode_cached(benchmark::State& state, std::string name, std::int64_t steps) {
  c10::InferenceMode guard;
  const std::int64_t context = kOptions.context_tokens, capacity = context + steps + 1;
  at::Tensor ids = prompt(context);
  auto& m = model_for(name);
  KvCache cache = m->make_cache(capacity);
  at::Tensor next;
  if (name == "bf16_native") {
    // The 512-token native prefill would take minutes here: fill the cache with the emulated model's
    // keys and values (the same weights, bf16 values) converted to bf16.
    auto& emulated = model_for("bf16_emulated");
    KvCache source = emulated->make_cache(capacity);
    next = last_logits(emulated, ids, &source).argmax(-1);
    for (std::int64_t l = 0; l < bench_config().num_hidden_layers; ++l) {
      auto [k, v] = source.layer(l);
      cache.append(l, k.to(at::kBFloat16), v.to(at::kBFloat16));
    }
    cache.append_mask(source.mask());
    cache.advance(source.length());
  } else {
    next = last_logits(m, ids, &cache).argmax(-1);  // (1, 1)
  }
  for (auto _ : state) next = last_logits(m, next, &cache).argmax(-1);
  state.counters["context"] = static_cast<double>(context);
  state.counters["tokens_per_s"] = benchmark::Counter(1.0, benchmark::Counter::kIsIterationInvariantRate);
}

void decode_recompute(benchmark::State& state, std::string name, std::int64_t context) {
  c10::InferenceMode guard;
  auto& m = model_for(name);
  at::Tensor ids = prompt(context);
  for (auto _ : state) {
    at::Tensor next = last_logits(m, ids, nullptr).argmax(-1);
    ids = at::cat({ids, next}, 1);
  }
  state.counters["context"] = static_cast<double>(context);
  state.counters["tokens_per_s"] = benchmark::Counter(1.0, benchmark::Counter::kIsIterationInvariantRate);
}

void add(const std::string& label, void (*fn)(benchmark::State&, std::string, std::int64_t), const std::string& name,
         std::int64_t arg, std::int64_t iterations) {
  benchmark::RegisterBenchmark(label.c_str(), fn, name, arg)
      ->Iterations(iterations)
      ->UseRealTime()
      ->MeasureProcessCPUTime()
      ->Unit(benchmark::kMillisecond);
}

void register_all() {
  const auto& o = kOptions;
  const std::string ctx = "/ctx" + std::to_string(o.context_tokens);
  const std::string short_ctx = "/ctx" + std::to_string(o.short_context_tokens) + "_short";
  for (const std::string name : {"fp32", "bf16_emulated"}) {
    add("Prefill/" + name + ctx, prefill, name, o.context_tokens, o.prefill_repeats);
    add("DecodeCached/" + name + ctx, decode_cached, name, o.cached_steps, o.cached_steps);
    add("DecodeRecompute/" + name + ctx, decode_recompute, name, o.context_tokens, o.recompute_steps);
  }
  add("Prefill/bf16_native" + short_ctx, prefill, "bf16_native", o.short_context_tokens, 1);
  add("DecodeCached/bf16_native" + ctx, decode_cached, "bf16_native", o.native_cached_steps, o.native_cached_steps);
  add("DecodeRecompute/bf16_native" + short_ctx, decode_recompute, "bf16_native", o.short_context_tokens, 1);
}

}  // namespace

int main(int argc, char** argv) {
  torch::set_num_threads(kOptions.threads);
  register_all();
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
