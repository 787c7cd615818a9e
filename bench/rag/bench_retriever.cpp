// Retriever speed: training triplets/s (the paper's ResMLP 1552 -> 256, batch 32) and top-2 query
// latency against a database the size of the default dataset A (13,608 entries x 256).
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "ragruss/rag/database.h"
#include "ragruss/rag/retriever.h"

namespace {

using namespace ragruss::rag;

void BM_TrainStep(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  at::set_num_threads(threads);
  torch::manual_seed(0);
  ResMlpOptions o;  // paper: 1552 -> 512 x 2 blocks -> 256
  ResMlp model(o);
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(3e-6).weight_decay(1e-5));
  const int batch = 32;
  const auto a = torch::randn({batch, o.input_dim}), p = torch::randn({batch, o.input_dim}),
             n = torch::randn({batch, o.input_dim});
  for (auto _ : state) {
    opt.zero_grad();
    auto loss = triplet_loss(model->forward(a), model->forward(p), model->forward(n), 0.75);
    loss.backward();
    opt.step();
  }
  state.SetItemsProcessed(state.iterations() * batch);
  state.counters["triplets_per_s"] = benchmark::Counter(static_cast<double>(state.iterations() * batch), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_TrainStep)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Top2Query(benchmark::State& state) {
  at::set_num_threads(1);
  const std::int64_t n = 13608, dim = 256;
  torch::manual_seed(1);
  std::vector<ContextItem> items(static_cast<std::size_t>(n));
  ContextDatabase db(torch::randn({n, dim}), items);
  const auto q = torch::randn({state.range(0), dim});
  for (auto _ : state) benchmark::DoNotOptimize(db.search(q, 2));
  state.SetItemsProcessed(state.iterations() * state.range(0));
  state.counters["s_per_query"] = benchmark::Counter(
      static_cast<double>(state.iterations() * state.range(0)),
      benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_Top2Query)->Arg(1)->Arg(64)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
