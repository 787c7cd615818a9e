// Training-step speed of the VLM steps on the embedded default's small LLaMA (configs/models/
// llm_tiny.yaml, vocabulary 680 as pretrain-lm trains it on the default dataset), random weights:
//   LmStep        pretrain-lm: causal LM over text, all weights train (8 sequences x 256 tokens)
//   ProjectorStep pretrain-projector: 8 dataset-B sequences (49 visual + 64 text tokens), LLM frozen
//   FinetuneStep  finetune: 4 dataset-C sequences with 2 contexts (6 x 49 visual + 200 text tokens),
//                 projector + LoRA r 16 train
// Counters: tokens/s (positions processed, wall time) and samples/s. Threads: RAGRUSS_BENCH_THREADS
// (default 2). The same steps in Python PyTorch: bench/vlm/vlm_step.py.
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <cstdlib>

#include "ragruss/core/config.h"
#include "ragruss/core/resources.h"
#include "ragruss/llm/llama.h"
#include "ragruss/llm/lora.h"
#include "ragruss/vlm/vlm.h"

namespace {

int bench_threads() {
  const char* t = std::getenv("RAGRUSS_BENCH_THREADS");
  return t ? std::atoi(t) : 2;
}

ragruss::llm::LlamaConfig tiny_config() {
  auto c = ragruss::config::load<ragruss::llm::LlamaConfig>(ragruss::find_resource("configs/models/llm_tiny.yaml"));
  c.vocab_size = 680;
  return c;
}

// One optimiser step over (B, T) tokens; `visual` > 0 positions come from the projector instead.
void train_step(benchmark::State& state, std::int64_t batch, std::int64_t text, std::int64_t visual, bool lora) {
  torch::set_num_threads(bench_threads());
  auto model = ragruss::llm::make_llama(tiny_config(), 1);
  const std::int64_t d = model->config().hidden_size;
  ragruss::vlm::ProjectorOptions po;
  po.input_dim = 128;
  po.output_dim = static_cast<int>(d);
  ragruss::vlm::Projector projector(po);
  std::vector<at::Tensor> params;
  if (visual == 0) {
    params = model->parameters();
  } else {
    for (auto& p : model->parameters()) p.set_requires_grad(false);
    if (lora) {
      ragruss::llm::LoraOptions lo;
      lo.r = 16;
      lo.alpha = 32;
      ragruss::llm::apply_lora(model, lo);
      for (auto& p : model->parameters())
        if (p.requires_grad()) params.push_back(p);
    }
    for (auto& p : projector->parameters()) params.push_back(p);
  }
  model->train();
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(1e-4));
  const std::int64_t t = text + visual;
  const at::Tensor ids = torch::randint(3, 680, {batch, t}, torch::kLong);
  const at::Tensor patches = torch::randn({batch, visual, 128});
  const at::Tensor mask = torch::ones({batch, t}, torch::kLong);
  for (auto _ : state) {
    opt.zero_grad();
    at::Tensor logits;
    if (visual == 0) {
      logits = model->forward(ids, mask);
    } else {
      const at::Tensor emb = model->embed(ids.narrow(1, 0, text));
      logits = model->forward_embeds(torch::cat({projector(patches), emb}, 1), mask);
    }
    const at::Tensor loss = ragruss::llm::causal_lm_loss(logits, ids);
    loss.backward();
    opt.step();
  }
  state.counters["tokens_per_s"] =
      benchmark::Counter(static_cast<double>(batch * t), benchmark::Counter::kIsIterationInvariantRate);
  state.counters["samples_per_s"] =
      benchmark::Counter(static_cast<double>(batch), benchmark::Counter::kIsIterationInvariantRate);
}

void LmStep(benchmark::State& s) { train_step(s, 8, 256, 0, false); }
void ProjectorStep(benchmark::State& s) { train_step(s, 8, 64, 49, false); }
void FinetuneStep(benchmark::State& s) { train_step(s, 4, 200, 6 * 49, true); }
BENCHMARK(LmStep)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(ProjectorStep)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(FinetuneStep)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);

}  // namespace

BENCHMARK_MAIN();
