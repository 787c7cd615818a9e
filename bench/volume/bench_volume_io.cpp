// MetaImage read throughput (MB/s of voxel data) on a B-mode-sized uint8 volume, uncompressed and
// zlib, from the page cache. The volume holds speckle-like noise over smooth structure so that zlib
// sees a realistic ratio rather than a trivially compressible block.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <filesystem>

#include "ragruss/core/rng.h"
#include "ragruss/volume/io.h"

namespace fs = std::filesystem;
using namespace ragruss;
using namespace ragruss::volume;

namespace {

struct BenchOptions {
  std::array<int, 3> size{233, 150, 400};  // voxels: the slicer benchmark's grid
  double spacing_mm = 0.3;
  std::uint64_t seed = 1;
};

const fs::path& bench_dir() {
  static const fs::path dir = [] {
    const fs::path d = fs::temp_directory_path() / ("ragruss_bench_volume_" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
  }();
  return dir;
}

VolumeU8 make_volume(const BenchOptions& o) {
  Geometry g;
  g.size = o.size;
  g.spacing_mm = Eigen::Vector3d::Constant(o.spacing_mm);
  VolumeU8 v(g);
  Rng rng(o.seed);
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const double base = 60.0 + 40.0 * ((i / 20 + j / 15) % 3);
        v.at(i, j, k) = static_cast<std::uint8_t>(std::min(255.0, base * (0.5 + rng.uniform())));
      }
  return v;
}

const fs::path& volume_file(bool compress) {
  static const fs::path raw = bench_dir() / "raw.mha", zlib = bench_dir() / "zlib.mha";
  static const bool written = [] {
    const VolumeU8 v = make_volume(BenchOptions{});
    write_volume(raw, v);
    WriteOptions o;
    o.compress = true;
    write_volume(zlib, v, o);
    return true;
  }();
  (void)written;
  return compress ? zlib : raw;
}

void read_mha(benchmark::State& state, bool compress) {
  const fs::path& path = volume_file(compress);
  std::size_t bytes = 0;
  for (auto _ : state) {
    const AnyVolume v = read_metaimage(path);
    bytes = v.bytes.size();
    benchmark::DoNotOptimize(v.bytes.data());
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(bytes) * state.iterations());
  state.counters["file_MB"] = static_cast<double>(fs::file_size(path)) / 1e6;
}

void BM_ReadMetaImageRaw(benchmark::State& state) { read_mha(state, false); }
void BM_ReadMetaImageZlib(benchmark::State& state) { read_mha(state, true); }
// The typed path subjects use: read + hand the bytes to a VolumeU8 without a copy.
void BM_ReadVolumeU8Raw(benchmark::State& state) {
  const fs::path& path = volume_file(false);
  std::size_t bytes = 0;
  for (auto _ : state) {
    const VolumeU8 v = read_volume_u8(path);
    bytes = v.voxels.size();
    benchmark::DoNotOptimize(v.voxels.data());
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(bytes) * state.iterations());
}
void BM_WriteMetaImageRaw(benchmark::State& state) {
  const VolumeU8 v = make_volume(BenchOptions{});
  for (auto _ : state) write_volume(bench_dir() / "w.mha", v);
  state.SetBytesProcessed(static_cast<std::int64_t>(v.voxels.size()) * state.iterations());
}

BENCHMARK(BM_ReadMetaImageRaw)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ReadMetaImageZlib)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ReadVolumeU8Raw)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_WriteMetaImageRaw)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  std::error_code ec;
  fs::remove_all(bench_dir(), ec);
  return 0;
}
