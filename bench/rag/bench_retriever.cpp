// Retriever speed: training triplets/s (the paper's ResMLP 1552 -> 256, batch 32) and top-2 query
// latency against a database the size of the default dataset A (13,608 entries x 256) and of the
// default with the encoder cohort's training split added (58,507 entries x 256, --extra-dataset) and of
// the database of the two-cohort retriever recipe (experiments/history.md), with the retriever-only cohort too (104,378
// entries).
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>
#include <initializer_list>
#include <map>
#include <memory>

#include "ragruss/rag/database.h"
#include "ragruss/rag/retriever.h"

namespace {

using namespace ragruss::rag;

void BM_TrainStep(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  at::set_num_threads(threads);
  torch::manual_seed(0);
  ResMlpOptions o;  // paper: 1552 -> 512 x 2 blocks -> 256
  o.input_dim = 1552;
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
  state.counters["triplets_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations() * batch), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_TrainStep)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// Top-2 search over the default database size, same data for every method:
//   OldGemv: the previous search (one query: at::mv over the fp32 rows; a batch: q x E^T; then
//            torch::topk), 14 MB of fp32 read per query;
//   Compact / Dense / Auto: ContextDatabase::search (exact; see database.h).
// Args = (queries per call, database entries). One thread. `rescored` = rows scored exactly per query.
// The Cold variants evict the caches (a 64 MB sweep, not timed) before every call, as happens when the
// search runs between LLM steps.
// Measured 2026-12-12 (AMD EPYC, 2 vCPUs, AVX2; load average 4.7, so CPU time is the figure), median
// of 3, CPU time per call: OldGemv/1 1349 us, Compact/1 182 us (59 rows rescored); OldGemv/64
// 18.85 ms, Compact/64 12.85 ms; Cold: OldGemv/1 1787 us, Auto/1 669 us.
// Measured 2026-12-17 (AMD EPYC, 2 vCPUs; load average 1.6: a 2-thread job beside it), median of 3,
// CPU time per call, 13,608 / 58,507 entries: OldGemv/1 342 / 3375 us, Compact/1 74 / 452 us (59 / 70
// rows rescored), Dense/1 1198 / 6053 us; per query at 64: Compact 100 / 499 us, Dense 98 / 452 us;
// Cold: OldGemv/1 665 / 3773 us, Auto/1 253 / 725 us. The int8 copy outgrows the cache at 58,507
// (15 MB), so the time grows 6x for 4.3x the rows; one query stays under 1 ms, warm or cold.
// Measured 2026-12-17 (same machine, load average 1.1), median of 3, 13,608 / 58,507 / 104,378 entries:
// Compact/1 89 / 439 / 1057 us (59 / 70 / 49 rows rescored), Compact/64 1086 us per query at 104,378,
// Dense/1 11.4 ms at 104,378; Cold Auto/1 233 / 991 / 1509 us. At make demo's 104,378 entries (both
// cohorts) the int8 scan reads 27 MB per query and one query takes about 1 ms warm, 1.5 ms cold: over
// the 1 ms goal on these random rows; real embeddings take the projected pass (Top2Real below).
// After the projection and exact-tau change (same machine, quiet), random rows: Compact/1 83 / 496 /
// 1,043 us, Cold Auto/1 219 / 773 / 1,284 us (random rows have no low-dimensional structure: int8 stays).
constexpr std::int64_t kDefaultEntries = 13608, kWithCohortEntries = 58507, kWithBothCohortsEntries = 104378;

const ContextDatabase& database_of(std::int64_t n) {
  static std::map<std::int64_t, ContextDatabase> built;
  auto it = built.find(n);
  if (it == built.end()) {
    torch::manual_seed(1);
    it =
        built.emplace(n, ContextDatabase(torch::randn({n, 256}), std::vector<ContextItem>(static_cast<std::size_t>(n))))
            .first;
  }
  return it->second;
}

TopK old_gemv_search(const ContextDatabase& db, const at::Tensor& queries, int k) {
  torch::NoGradGuard no_grad;
  const at::Tensor qn = torch::nn::functional::normalize(queries, torch::nn::functional::NormalizeFuncOptions().dim(1));
  const at::Tensor scores =
      qn.size(0) == 1 ? at::mv(db.embeddings(), qn[0]).unsqueeze(0) : torch::matmul(qn, db.embeddings().t());
  auto [values, indices] = torch::topk(scores, k, 1, true, true);
  return {indices, values};
}

void evict_caches() {
  static std::vector<char> sweep(64 << 20, 1);
  volatile char sink = 0;
  for (std::size_t i = 0; i < sweep.size(); i += 64) sweep[i] = static_cast<char>(sweep[i] + 1);
  sink = sweep[sweep.size() / 2];
  (void)sink;
}

template <int Method, bool Cold>
void BM_Top2(benchmark::State& state) {
  at::set_num_threads(1);
  const auto& db = database_of(state.range(1));
  torch::manual_seed(2);
  const auto q = torch::randn({state.range(0), db.dim()});
  SearchStats stats;
  for (auto _ : state) {
    if (Cold) {
      state.PauseTiming();
      evict_caches();
      state.ResumeTiming();
    }
    if (Method < 0)
      benchmark::DoNotOptimize(old_gemv_search(db, q, 2));
    else
      benchmark::DoNotOptimize(db.search(q, 2, {}, static_cast<SearchMethod>(Method), &stats));
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
  state.counters["s_per_query"] = benchmark::Counter(static_cast<double>(state.iterations() * state.range(0)),
                                                     benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  if (stats.queries) state.counters["rescored"] = static_cast<double>(stats.rescored) / stats.queries;
}
// The same search over a real trained database (make demo's runs/demo/retriever/database, or the folder
// in RAGRUSS_BENCH_DATABASE): real embeddings cluster tightly (the top-2 cosines are ~0.9999), which
// random rows do not. Queries: 64 database rows spread over the subjects, each searched with its own
// subject excluded, as eval-topk's held-out queries are. Skipped when the folder is absent (run from
// the repository root). RAGRUSS_BENCH_PROJECTION=m forces the projection (0: the int8 pass).
// Measured 2026-12-17 (AMD EPYC, 2 vCPUs, quiet: load average 1.0), median of 3, make demo's database
// (104,378 x 256, both cohorts): chosen projection m = 16, Top2Real/Auto/1 272 us warm (155 rows scored
// exactly), 481 us cold, 265 us per query at 64; the int8 pass on the same rows 3,444 us warm, 5,540 us
// cold (14,800 rows scored exactly: its ~1e-2 error cannot separate neighbours at cosine ~0.9999).
// Forced m = 8 / 16 / 24 / 32: warm 438 / 317 / 301 / 592 us, cold 620 / 579 / 648 / 1,188 us
// (466 / 155 / 101 / 63 rows). LoadRealDatabase 2.56 s with the projection chosen, 1.42 s without.
std::filesystem::path real_database_dir() {
  const char* env = std::getenv("RAGRUSS_BENCH_DATABASE");
  return env ? env : "runs/demo/retriever/database";
}
DatabaseOptions real_options() {  // RAGRUSS_BENCH_PROJECTION: force a projection (0 = none); unset = chosen
  DatabaseOptions options;
  if (const char* m = std::getenv("RAGRUSS_BENCH_PROJECTION")) options.projection = std::atoi(m);
  return options;
}
struct RealQueries {
  ContextDatabase db;
  at::Tensor queries;                 // (64, E)
  std::vector<std::string> excluded;  // subject of each query
};
const RealQueries* real_database() {
  static const std::unique_ptr<RealQueries> real = []() -> std::unique_ptr<RealQueries> {
    const auto dir = real_database_dir();
    if (!std::filesystem::exists(dir / "database.json")) return nullptr;
    auto r = std::make_unique<RealQueries>();
    r->db = ContextDatabase::load(dir, real_options());
    constexpr std::int64_t kQueries = 64;
    std::vector<std::int64_t> rows;
    for (std::int64_t i = 0; i < kQueries; ++i) rows.push_back((2 * i + 1) * r->db.size() / (2 * kQueries));
    r->queries = r->db.embeddings().index_select(0, torch::tensor(rows)).clone();
    for (auto i : rows) r->excluded.push_back(r->db.item(i).subject);
    return r;
  }();
  return real.get();
}
// Loading the real database: read + normalise + the int8 copy + the projection choice (calibration).
void BM_LoadRealDatabase(benchmark::State& state) {
  const auto dir = real_database_dir();
  if (!std::filesystem::exists(dir / "database.json")) {
    state.SkipWithError("no real database: set RAGRUSS_BENCH_DATABASE or run make demo");
    return;
  }
  at::set_num_threads(1);
  for (auto _ : state) benchmark::DoNotOptimize(ContextDatabase::load(dir, real_options()));
}
BENCHMARK(BM_LoadRealDatabase)->Name("LoadRealDatabase")->Iterations(2)->Unit(benchmark::kMillisecond)->UseRealTime();

template <int Method, bool Cold>
void BM_Top2Real(benchmark::State& state) {
  const RealQueries* real = real_database();
  if (!real) {
    state.SkipWithError("no real database: set RAGRUSS_BENCH_DATABASE or run make demo");
    return;
  }
  at::set_num_threads(1);
  const std::int64_t batch = state.range(0);
  SearchStats stats;
  std::int64_t next = 0;
  for (auto _ : state) {
    if (Cold) {
      state.PauseTiming();
      evict_caches();
      state.ResumeTiming();
    }
    const std::int64_t q0 = next % (64 / batch) * batch;
    const std::vector<std::string> ex(real->excluded.begin() + q0, real->excluded.begin() + q0 + batch);
    benchmark::DoNotOptimize(
        real->db.search(real->queries.narrow(0, q0, batch), 2, ex, static_cast<SearchMethod>(Method), &stats));
    ++next;
  }
  state.counters["entries"] = static_cast<double>(real->db.size());
  state.counters["projection"] = static_cast<double>(real->db.projection_directions());
  state.counters["s_per_query"] = benchmark::Counter(static_cast<double>(state.iterations() * batch),
                                                     benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  if (stats.queries) state.counters["rescored"] = static_cast<double>(stats.rescored) / stats.queries;
}
constexpr int kOld = -1;
constexpr int kAuto = static_cast<int>(SearchMethod::kAuto), kCompact = static_cast<int>(SearchMethod::kCompact),
              kDense = static_cast<int>(SearchMethod::kDense);
// Every database size for every query count given.
void sizes(benchmark::internal::Benchmark* b, std::initializer_list<std::int64_t> queries) {
  for (const std::int64_t n : {kDefaultEntries, kWithCohortEntries, kWithBothCohortsEntries})
    for (const std::int64_t q : queries) b->Args({q, n});
  b->Unit(benchmark::kMicrosecond)->UseRealTime();
}
BENCHMARK_TEMPLATE(BM_Top2, kOld, false)->Name("Top2/OldGemv")->Apply([](benchmark::internal::Benchmark* b) {
  sizes(b, {1, 8, 64});
});
BENCHMARK_TEMPLATE(BM_Top2, kCompact, false)->Name("Top2/Compact")->Apply([](benchmark::internal::Benchmark* b) {
  sizes(b, {1, 8, 64});
});
BENCHMARK_TEMPLATE(BM_Top2, kDense, false)->Name("Top2/Dense")->Apply([](benchmark::internal::Benchmark* b) {
  sizes(b, {1, 8, 64});
});
BENCHMARK_TEMPLATE(BM_Top2, kAuto, false)->Name("Top2/Auto")->Apply([](benchmark::internal::Benchmark* b) {
  sizes(b, {1, 64});
});
BENCHMARK_TEMPLATE(BM_Top2, kOld, true)->Name("Top2Cold/OldGemv")->Apply([](benchmark::internal::Benchmark* b) {
  sizes(b, {1});
});
BENCHMARK_TEMPLATE(BM_Top2, kAuto, true)->Name("Top2Cold/Auto")->Apply([](benchmark::internal::Benchmark* b) {
  sizes(b, {1});
});

BENCHMARK_TEMPLATE(BM_Top2Real, kAuto, false)
    ->Name("Top2Real/Auto")
    ->Arg(1)
    ->Arg(64)
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime();
BENCHMARK_TEMPLATE(BM_Top2Real, kCompact, false)
    ->Name("Top2Real/Compact")
    ->Arg(1)
    ->Arg(64)
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime();
BENCHMARK_TEMPLATE(BM_Top2Real, kAuto, true)
    ->Name("Top2RealCold/Auto")
    ->Arg(1)
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
