// Seconds per synthetic subject on one core (issue 3: at most 5 s at the default preset), for the
// default and fast presets, and the label rasterisation alone. Subjects differ per iteration (index),
// as in a real run.
#include <benchmark/benchmark.h>

#include "ragruss/phantom/options.h"
#include "ragruss/phantom/phantom.h"

namespace {

void generate(benchmark::State& state, const std::string& preset) {
  const ragruss::phantom::PhantomOptions options = ragruss::phantom::load_options(preset);
  ragruss::phantom::GenerateOptions g;
  g.threads = 1;
  std::size_t index = 0, voxels = 0;
  for (auto _ : state) {
    const auto s = ragruss::phantom::generate_subject(options, 1, index++, g);
    voxels += s.image.voxels.size();
    benchmark::DoNotOptimize(s.image.voxels.data());
  }
  state.counters["voxels_per_subject"] = double(voxels) / state.iterations();
  state.counters["s_per_subject"] =
      benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}

void labels_only(benchmark::State& state, const std::string& preset) {
  const ragruss::phantom::PhantomOptions options = ragruss::phantom::load_options(preset);
  std::size_t index = 0;
  for (auto _ : state) {
    const auto p = ragruss::phantom::sample_parameters(options, 1, index);
    const auto labels = ragruss::phantom::rasterise_labels(options, p, 1, index++, 1);
    benchmark::DoNotOptimize(labels.voxels.data());
  }
}

BENCHMARK_CAPTURE(generate, default_preset, std::string("default"))->Unit(benchmark::kSecond)->Iterations(4);
BENCHMARK_CAPTURE(generate, fast_preset, std::string("fast"))->Unit(benchmark::kMillisecond)->Iterations(20);
BENCHMARK_CAPTURE(labels_only, default_preset, std::string("default"))->Unit(benchmark::kMillisecond)->Iterations(4);

}  // namespace

BENCHMARK_MAIN();
