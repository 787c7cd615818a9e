// Checkpoint read throughput (MB/s of file) on a ~200 MB ViT-like state dict from the page cache:
// safetensors opened memory-mapped (zero-copy: validation only), safetensors with every byte touched,
// safetensors write, and the same tensors as a torch.save zip (.bin) through the restricted unpickler.
#include <benchmark/benchmark.h>
#include <torch/torch.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "ragruss/checkpoint/checkpoint.h"

namespace fs = std::filesystem;
using namespace ragruss::checkpoint;

namespace {

struct BenchOptions {
  int layers = 16;  // blocks, each with q/k/v/o (width^2) and an MLP (2 x width x 4 width)
  int width = 512;  // hidden size: 16 x 12 x 512^2 x 4 bytes ~ 201 MB of matrices
  std::uint64_t seed = 1;
};

const fs::path& bench_dir() {
  static const fs::path dir = [] {
    const fs::path d = fs::temp_directory_path() / ("ragruss_bench_checkpoint_" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
  }();
  return dir;
}

const TensorMap& state() {
  static const TensorMap m = [] {
    const BenchOptions o;
    torch::manual_seed(o.seed);
    TensorMap t;
    const std::int64_t w = o.width;
    for (int l = 0; l < o.layers; ++l) {
      const std::string p = "encoder.layers." + std::to_string(l) + ".";
      for (const char* n : {"q_proj", "k_proj", "v_proj", "out_proj"}) {
        t[p + "self_attn." + n + ".weight"] = torch::randn({w, w});
        t[p + "self_attn." + n + ".bias"] = torch::randn({w});
      }
      t[p + "mlp.fc1.weight"] = torch::randn({4 * w, w});
      t[p + "mlp.fc2.weight"] = torch::randn({w, 4 * w});
      t[p + "layer_norm1.weight"] = torch::ones({w});
    }
    t["embeddings.position_ids"] = torch::arange(50, torch::kLong);
    return t;
  }();
  return m;
}

// RAGRUSS_BENCH_CHECKPOINT_DIR (set by load_vs_python.sh) points at model.safetensors and
// pytorch_model.bin written by Python, so both sides read the same files.
fs::path external_file(const char* name) {
  const char* dir = std::getenv("RAGRUSS_BENCH_CHECKPOINT_DIR");
  return dir && *dir ? fs::path(dir) / name : fs::path();
}

const fs::path& safetensors_file() {
  static const fs::path p = [] {
    if (fs::path e = external_file("model.safetensors"); !e.empty()) return e;
    const fs::path f = bench_dir() / "model.safetensors";
    write_safetensors(f, state());
    return f;
  }();
  return p;
}

const fs::path& bin_file() {
  static const fs::path p = [] {
    if (fs::path e = external_file("pytorch_model.bin"); !e.empty()) return e;
    // torch::pickle_save writes the zip layout torch.save uses, with a plain dict.
    c10::Dict<std::string, at::Tensor> dict;
    for (const auto& [k, v] : state()) dict.insert(k, v);
    const std::vector<char> bytes = torch::pickle_save(dict);
    const fs::path f = bench_dir() / "pytorch_model.bin";
    std::ofstream(f, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    return f;
  }();
  return p;
}

void set_bytes(benchmark::State& s, const fs::path& f) {
  s.SetBytesProcessed(static_cast<std::int64_t>(s.iterations() * fs::file_size(f)));
  s.counters["file_MB"] = static_cast<double>(fs::file_size(f)) / 1e6;
}

void BM_SafetensorsOpenZeroCopy(benchmark::State& s) {
  const fs::path& f = safetensors_file();
  for (auto _ : s) {
    SafetensorsFile file = read_safetensors(f);
    benchmark::DoNotOptimize(file.tensors.size());
  }
  set_bytes(s, f);
}
BENCHMARK(BM_SafetensorsOpenZeroCopy)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_SafetensorsReadTouchAll(benchmark::State& s) {
  const fs::path& f = safetensors_file();
  for (auto _ : s) {
    SafetensorsFile file = read_safetensors(f);
    double sum = 0;
    for (const auto& [k, t] : file.tensors) sum += t.sum().item<double>();
    benchmark::DoNotOptimize(sum);
  }
  set_bytes(s, f);
}
BENCHMARK(BM_SafetensorsReadTouchAll)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_SafetensorsWrite(benchmark::State& s) {
  const fs::path f = bench_dir() / "written.safetensors";
  for (auto _ : s) write_safetensors(f, state());
  set_bytes(s, f);
}
BENCHMARK(BM_SafetensorsWrite)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_TorchZipRead(benchmark::State& s) {
  const fs::path& f = bin_file();
  for (auto _ : s) {
    TensorMap m = read_torch_zip(f);
    benchmark::DoNotOptimize(m.size());
  }
  set_bytes(s, f);
}
BENCHMARK(BM_TorchZipRead)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  std::error_code ec;
  fs::remove_all(bench_dir(), ec);
  return 0;
}
