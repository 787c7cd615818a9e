// LLaMA speed on a ~134M-parameter config (hidden 768, 12 layers, 12 heads, SwiGLU 2048, vocab 32000,
// untied output; random weights), 2 threads, fp32 and bf16: prefill tokens/s at 512 tokens, and
// decode tokens/s at 512 tokens of context with the KV cache and without it (recomputing the
// whole sequence every step). Goal: cached decode >= 10x the recomputing decode. Rates use wall
// time (torch runs two threads). bf16 is only fast where the CPU has AVX512-BF16/AMX.
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "ragruss/llm/llama.h"

namespace {

using ragruss::llm::LlamaConfig;
using ragruss::llm::LlamaForCausalLM;

struct BenchOptions {
  std::int64_t context_tokens = 512;
  int threads = 2;
  std::int64_t cached_steps = 16;     // timed decode steps with the cache (context 512 -> 528)
  std::int64_t recompute_steps = 2;   // timed decode steps without it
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

LlamaForCausalLM& model_for(const std::string& precision) {
  static std::map<std::string, LlamaForCausalLM> models;
  auto it = models.find(precision);
  if (it == models.end()) {
    ragruss::llm::LlamaLoadOptions o;
    o.precision = precision;
    it = models.emplace(precision, ragruss::llm::make_llama(bench_config(), 1, o)).first;
    it->second->eval();
  }
  return it->second;
}

at::Tensor prompt() { return torch::randint(3, 32000, {1, kOptions.context_tokens}, at::kLong); }

// Final hidden states of the last position only through the output projection, as generation does.
at::Tensor last_logits(LlamaForCausalLM& m, const at::Tensor& ids, ragruss::llm::KvCache* cache) {
  at::Tensor h = m->hidden(m->embed(ids), {}, cache);
  return m->logits_from_hidden(h.narrow(1, h.size(1) - 1, 1));
}

void BM_Prefill(benchmark::State& state, const std::string& precision) {
  c10::InferenceMode guard;
  auto& m = model_for(precision);
  at::Tensor ids = prompt();
  for (auto _ : state) benchmark::DoNotOptimize(last_logits(m, ids, nullptr));
  state.counters["tokens_per_s"] =
      benchmark::Counter(static_cast<double>(kOptions.context_tokens), benchmark::Counter::kIsIterationInvariantRate);
}

void BM_DecodeCached(benchmark::State& state, const std::string& precision) {
  c10::InferenceMode guard;
  auto& m = model_for(precision);
  at::Tensor ids = prompt();
  ragruss::llm::KvCache cache = m->make_cache(kOptions.context_tokens + kOptions.cached_steps + 1);
  at::Tensor next = last_logits(m, ids, &cache).argmax(-1);  // (1, 1)
  for (auto _ : state) next = last_logits(m, next, &cache).argmax(-1);
  state.counters["tokens_per_s"] = benchmark::Counter(1.0, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_DecodeRecompute(benchmark::State& state, const std::string& precision) {
  c10::InferenceMode guard;
  auto& m = model_for(precision);
  at::Tensor ids = prompt();
  for (auto _ : state) {
    at::Tensor next = last_logits(m, ids, nullptr).argmax(-1);
    ids = at::cat({ids, next}, 1);
  }
  state.counters["tokens_per_s"] = benchmark::Counter(1.0, benchmark::Counter::kIsIterationInvariantRate);
}

}  // namespace

BENCHMARK_CAPTURE(BM_Prefill, fp32, std::string("fp32"))->Iterations(kOptions.prefill_repeats)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Prefill, bf16, std::string("bf16"))->Iterations(kOptions.prefill_repeats)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_DecodeCached, fp32, std::string("fp32"))->Iterations(kOptions.cached_steps)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_DecodeCached, bf16, std::string("bf16"))->Iterations(kOptions.cached_steps)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_DecodeRecompute, fp32, std::string("fp32"))->Iterations(kOptions.recompute_steps)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_DecodeRecompute, bf16, std::string("bf16"))->Iterations(kOptions.recompute_steps)->UseRealTime()->Unit(benchmark::kMillisecond);

int main(int argc, char** argv) {
  torch::set_num_threads(kOptions.threads);
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
