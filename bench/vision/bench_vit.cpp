// ViT-B/32-shaped CLIP vision encoder (768 wide, 12 layers, 12 heads, patch 32, 224 px, quick_gelu;
// seeded random weights): images/s for one batch through hidden_states[-2] (the 11 layers the
// pipeline runs), fp32 and bf16; and the embedded default (configs/models/tiny.yaml: 128 wide, 4
// layers) with one view and with the 2 x 2 shifted views configs/features/default.yaml averages.
//
//   bench_vit [--threads=N] [--batch=N] [google benchmark flags]
//
// bench/vision/vit_vs_python.sh runs it next to the same architecture in Python PyTorch.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "ragruss/vision/encoder.h"

namespace {

using ragruss::vision::EncoderOptions;
using ragruss::vision::VisionConfig;
using ragruss::vision::VisionEncoder;

struct BenchSetup {
  int threads = 2;          // torch intra-op threads
  int batch = 32;           // images per forward pass
  int layer = -2;           // hidden state the pipeline uses
  std::uint64_t seed = 11;  // weights and pixels
};
BenchSetup g_setup;

VisionConfig vit_b32() {
  VisionConfig c;  // CLIPVisionConfig defaults: ViT-B/32
  c.hidden_size = 768;
  c.intermediate_size = 3072;
  c.num_hidden_layers = 12;
  c.num_attention_heads = 12;
  c.patch_size = 32;
  c.image_size = 224;
  c.hidden_act = "quick_gelu";
  return c;
}

VisionConfig tiny() {
  VisionConfig c = vit_b32();
  c.hidden_size = 128;
  c.intermediate_size = 512;
  c.num_hidden_layers = 4;
  c.num_attention_heads = 2;
  return c;
}

void BM_Vit(benchmark::State& state, const VisionConfig& config, const std::string& precision, int shift_grid) {
  EncoderOptions o;
  o.precision = precision;
  o.batch_size = g_setup.batch;
  o.layer = g_setup.layer;
  o.shift_grid = shift_grid;
  const VisionEncoder enc = VisionEncoder::random(config, g_setup.seed, o);
  at::manual_seed(g_setup.seed);
  const at::Tensor pixels = at::randn({g_setup.batch, 3, 224, 224});
  benchmark::DoNotOptimize(enc.encode(pixels).cls.data_ptr());  // warm-up: allocator, oneDNN primitives
  for (auto _ : state) {
    const auto out = enc.encode(pixels);
    benchmark::DoNotOptimize(out.patches.data_ptr());
  }
  state.SetItemsProcessed(state.iterations() * g_setup.batch);
  state.SetLabel(enc.precision_description() + ", batch " + std::to_string(g_setup.batch) + ", " +
                 std::to_string(shift_grid * shift_grid) + " view(s), " + std::to_string(at::get_num_threads()) +
                 " threads");
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<char*> rest;
  for (int i = 0; i < argc; ++i) {
    if (std::strncmp(argv[i], "--threads=", 10) == 0) {
      g_setup.threads = std::atoi(argv[i] + 10);
    } else if (std::strncmp(argv[i], "--batch=", 8) == 0) {
      g_setup.batch = std::atoi(argv[i] + 8);
    } else {
      rest.push_back(argv[i]);
    }
  }
  if (g_setup.threads < 1 || g_setup.batch < 1) {
    std::fprintf(stderr, "bench_vit: --threads and --batch must be >= 1\n");
    return 2;
  }
  at::set_num_threads(g_setup.threads);
  auto add = [](const std::string& name, const VisionConfig& c, const char* precision, int grid) {
    benchmark::RegisterBenchmark(name.c_str(), BM_Vit, c, std::string(precision), grid)
        ->Unit(benchmark::kMillisecond)
        ->MeasureProcessCPUTime()  // all threads' CPU time: comparable when the machine is shared
        ->UseRealTime()
        ->MinTime(5.0);
  };
  for (const char* p : {"fp32", "bf16"}) add(std::string("BM_VitB32/") + p, vit_b32(), p, 1);
  add("BM_TinyVit/fp32/1view", tiny(), "fp32", 1);
  add("BM_TinyVit/fp32/2x2views", tiny(), "fp32", 2);
  int n = static_cast<int>(rest.size());
  benchmark::Initialize(&n, rest.data());
  if (benchmark::ReportUnrecognizedArguments(n, rest.data())) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
