// Demonstrations + datasets over N phantom subjects (phantom generation excluded from the timing).
//   RAGRUSS_BENCH_SUBJECTS (default 32), RAGRUSS_BENCH_PRESET (default|fast, default "default"),
//   RAGRUSS_BENCH_THREADS (default 2). Phantoms are generated once into
//   $TMPDIR/ragruss_bench_dataset_<preset>_<n>/phantoms and reused by later runs.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <cstdlib>
#include <filesystem>

#include "ragruss/core/config.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/progress.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/demo/expert.h"
#include "ragruss/phantom/options.h"
#include "ragruss/phantom/phantom.h"

namespace fs = std::filesystem;

namespace {

int env_int(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v ? std::atoi(v) : fallback;
}
std::string env_str(const char* name, const char* fallback) {
  const char* v = std::getenv(name);
  return v ? v : fallback;
}

// CPU seconds of the whole process (all threads): on a shared machine this, divided by the cores,
// bounds the wall time an idle machine would need.
double process_cpu_s() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

struct Setup {
  int subjects = env_int("RAGRUSS_BENCH_SUBJECTS", 32);
  int threads = env_int("RAGRUSS_BENCH_THREADS", 2);
  std::string preset = env_str("RAGRUSS_BENCH_PRESET", "default");
  fs::path root = fs::temp_directory_path() / ("ragruss_bench_dataset_" + preset + "_" + std::to_string(subjects));
  Setup() {
    ragruss::Progress::set_enabled(false);
    if (!fs::exists(root / "phantoms" / "manifest.json")) {
      ragruss::phantom::PhantomRequest req;
      req.out = root / "phantoms";
      req.subjects = static_cast<std::size_t>(subjects);
      req.seed = 0;
      req.threads = threads;
      req.preset = preset;
      ragruss::phantom::run_phantom(ragruss::phantom::load_options(preset, ragruss::config::empty_document()), req);
    }
  }
};

Setup& setup() {
  static Setup s;
  return s;
}

void BM_Demos(benchmark::State& state) {
  Setup& s = setup();
  ragruss::demo::DemosSummary summary;
  const double cpu0 = process_cpu_s();
  for (auto _ : state)
    summary =
        ragruss::demo::run_demos({s.root / "phantoms", s.root / "demos", ragruss::demo::DemosOptions{}, 0, s.threads});
  state.counters["process_cpu_s"] = process_cpu_s() - cpu0;
  state.counters["subjects"] = summary.subjects;
  state.counters["frames"] = static_cast<double>(summary.frames);
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(summary.frames) * state.iterations(), benchmark::Counter::kIsRate);
}

void BM_Dataset(benchmark::State& state) {
  Setup& s = setup();
  if (!fs::exists(s.root / "demos" / "manifest.json"))
    ragruss::demo::run_demos({s.root / "phantoms", s.root / "demos", ragruss::demo::DemosOptions{}, 0, s.threads});
  ragruss::dataset::DatasetRequest o;
  o.demos_dir = s.root / "demos";
  o.recipe_file = "datasets/carotid.yaml";
  const int test = std::max(1, s.subjects / 8);
  o.recipe_sets = {"split.train_count=" + std::to_string(s.subjects - test),
                   "split.test_count=" + std::to_string(test)};
  o.out_dir = s.root / "dataset";
  o.threads = s.threads;
  ragruss::dataset::DatasetCounts c;
  const double cpu0 = process_cpu_s();
  for (auto _ : state) c = ragruss::dataset::run_dataset(o);
  state.counters["process_cpu_s"] = process_cpu_s() - cpu0;
  state.counters["windows"] = static_cast<double>(c.windows);
  state.counters["train_windows"] = static_cast<double>(c.train_windows);
  state.counters["frames"] = static_cast<double>(c.frames);
}

BENCHMARK(BM_Demos)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_Dataset)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
