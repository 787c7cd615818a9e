// Slicer throughput: 224 x 224 uint8 trilinear frames per second on one thread, transverse and
// 45-degree oblique (about the depth axis) poses spread along a 233 x 150 x 400 uint8 volume.
//
//   bench_slicer [google benchmark flags]
//   bench_slicer --write-fixture DIR   writes the volume, the poses and our frames for
//                                      bench/sim/slicer_vs_vtk.py, then exits
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "ragruss/core/fileio.h"
#include "ragruss/core/rng.h"
#include "ragruss/sim/slicer.h"

namespace {

using ragruss::sim::ProbeOptions;
using ragruss::sim::Slicer;
using ragruss::volume::Geometry;
using ragruss::volume::VolumeU8;

struct BenchSetup {
  int size_x = 233, size_y = 150, size_z = 400;  // voxels (the reference grid)
  double spacing_mm = 0.3;                       // isotropic, DESIGN default grid
  int pose_count = 64;                           // poses cycled through by the timing loops
  double z_first_mm = 20.0, z_last_mm = 100.0;   // pose spread along the vessel axis, mm
  double lateral_jitter_mm = 1.0;                // +- lateral offset per pose, mm
  std::uint64_t seed = 7;
};

// Random-ish content: smooth depth/lateral structure plus per-voxel noise, so neither caches nor
// branch predictors see a constant image.
const VolumeU8& bench_volume() {
  static const VolumeU8 volume = [] {
    const BenchSetup s;
    Geometry g;
    g.size = {s.size_x, s.size_y, s.size_z};
    g.spacing_mm = Eigen::Vector3d::Constant(s.spacing_mm);
    g.origin_mm = Eigen::Vector3d(-0.5 * (s.size_x - 1) * s.spacing_mm, 0.0, 0.0);
    VolumeU8 v(g);
    ragruss::Rng rng(s.seed, {1});
    for (int k = 0; k < s.size_z; ++k)
      for (int j = 0; j < s.size_y; ++j)
        for (int i = 0; i < s.size_x; ++i) {
          const int smooth = (i * 3 + j * 5 + k) % 128;
          v.at(i, j, k) = static_cast<std::uint8_t>(smooth + rng.uniform_int(128));
        }
    return v;
  }();
  return volume;
}

std::vector<Eigen::Isometry3d> bench_poses(double rotation_deg) {
  const BenchSetup s;
  ragruss::Rng rng(s.seed, {2});
  std::vector<Eigen::Isometry3d> poses;
  for (int p = 0; p < s.pose_count; ++p) {
    const double z = s.z_first_mm + (s.z_last_mm - s.z_first_mm) * p / (s.pose_count - 1);
    const double x = rng.uniform(-s.lateral_jitter_mm, s.lateral_jitter_mm);
    poses.push_back(ragruss::sim::probe_pose(Eigen::Vector3d(x, 0.0, z), rotation_deg));
  }
  return poses;
}

void run_frames(benchmark::State& state, double rotation_deg, const ProbeOptions& options, double tilt_deg = 0.0) {
  const Slicer slicer(bench_volume(), options);
  auto poses = bench_poses(rotation_deg);
  // A tilt about the probe's lateral axis leaves no index axis in the plane: the general path.
  for (auto& p : poses)
    p.linear() = p.linear() * Eigen::AngleAxisd(tilt_deg * M_PI / 180.0, Eigen::Vector3d::UnitX()).toRotationMatrix();
  std::vector<std::uint8_t> frame(std::size_t(options.rows) * options.columns);
  std::size_t i = 0;
  double coverage = 0.0;
  for (auto _ : state) {
    coverage += slicer.render(poses[i], frame.data()).coverage;
    benchmark::DoNotOptimize(frame.data());
    benchmark::ClobberMemory();
    i = (i + 1) % poses.size();
  }
  state.counters["frames_per_s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["coverage"] = coverage / double(state.iterations());
}

void BM_SlicerTransverse(benchmark::State& state) { run_frames(state, 0.0, ProbeOptions{}); }
void BM_SlicerOblique45(benchmark::State& state) { run_frames(state, 45.0, ProbeOptions{}); }
void BM_SlicerLongitudinal(benchmark::State& state) { run_frames(state, 90.0, ProbeOptions{}); }
void BM_SlicerTilted(benchmark::State& state) { run_frames(state, 45.0, ProbeOptions{}, 10.0); }
void BM_SlicerTransverseSlab3(benchmark::State& state) {
  ProbeOptions o;
  o.elevation_thickness_mm = 1.0;
  o.elevation_planes = 3;
  run_frames(state, 0.0, o);
}

void BM_SlicerLabels(benchmark::State& state) {
  const ProbeOptions options;
  const auto poses = bench_poses(state.range(0));
  std::vector<std::uint8_t> frame(std::size_t(options.rows) * options.columns);
  std::size_t i = 0;
  for (auto _ : state) {
    Slicer::render_labels(bench_volume(), options, poses[i], frame.data());
    benchmark::DoNotOptimize(frame.data());
    i = (i + 1) % poses.size();
  }
  state.counters["frames_per_s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
}

void BM_SlicerBatch(benchmark::State& state) {
  const ProbeOptions options;
  const Slicer slicer(bench_volume(), options);
  const auto poses = bench_poses(45.0);
  std::vector<std::uint8_t> frames(poses.size() * options.rows * options.columns);
  const int threads = static_cast<int>(state.range(0));
  for (auto _ : state) {
    slicer.render_batch(poses, frames.data(), threads);
    benchmark::DoNotOptimize(frames.data());
  }
  state.counters["frames_per_s"] =
      benchmark::Counter(double(state.iterations()) * poses.size(), benchmark::Counter::kIsRate);
}

BENCHMARK(BM_SlicerTransverse)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SlicerOblique45)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SlicerLongitudinal)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SlicerTilted)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SlicerTransverseSlab3)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SlicerLabels)->Arg(0)->Arg(45)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SlicerBatch)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// Fixture for the VTK comparison: volume.raw (uint8, x fastest), grid.txt, poses.txt (one pose per
// line: kind, then the 4 x 4 probe->world matrix row-major) and frames.raw (our frames in order).
int write_fixture(const std::filesystem::path& dir) {
  ragruss::ensure_output_dir(dir);
  const VolumeU8& v = bench_volume();
  const Geometry& g = v.geometry;
  const ProbeOptions options;
  ragruss::write_file_atomic(dir / "volume.raw",
                             std::string_view(reinterpret_cast<const char*>(v.voxels.data()), v.voxels.size()));
  std::ostringstream grid;
  grid.precision(17);
  grid << g.size[0] << " " << g.size[1] << " " << g.size[2] << "\n"
       << g.spacing_mm.x() << " " << g.spacing_mm.y() << " " << g.spacing_mm.z() << "\n"
       << g.origin_mm.x() << " " << g.origin_mm.y() << " " << g.origin_mm.z() << "\n"
       << options.footprint_width_mm << " " << options.depth_mm << " " << options.columns << " " << options.rows
       << "\n";
  ragruss::write_file_atomic(dir / "grid.txt", grid.str());
  const Slicer slicer(v, options);
  std::ostringstream poses_text;
  poses_text.precision(17);
  std::string frames;
  std::vector<std::uint8_t> frame(std::size_t(options.rows) * options.columns);
  for (const auto& [kind, deg] : {std::pair<const char*, double>{"transverse", 0.0}, {"oblique45", 45.0}}) {
    for (const auto& pose : bench_poses(deg)) {
      poses_text << kind;
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) poses_text << " " << pose.matrix()(r, c);
      poses_text << "\n";
      slicer.render(pose, frame.data());
      frames.append(reinterpret_cast<const char*>(frame.data()), frame.size());
    }
  }
  ragruss::write_file_atomic(dir / "poses.txt", poses_text.str());
  ragruss::write_file_atomic(dir / "frames.raw", frames);
  std::cout << "fixture written to " << dir.string() << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  for (int i = 1; i + 1 < argc; ++i)
    if (std::strcmp(argv[i], "--write-fixture") == 0) {
      try {
        return write_fixture(argv[i + 1]);
      } catch (const std::exception& e) {
        std::cerr << "bench_slicer: " << e.what() << "\n";
        return 1;
      }
    }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
