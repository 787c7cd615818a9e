// Slicer geometry and sampling against a straightforward reference: pixel centre -> world (probe.h
// formula) -> continuous index -> naive trilinear / nearest neighbour, all in double.
#include "ragruss/sim/slicer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "ragruss/core/error.h"
#include "ragruss/core/rng.h"

namespace ragruss::sim {
namespace {

using volume::Geometry;
using volume::VolumeU8;

// A small probe keeps the reference comparisons fast: 20 x 15 mm as 32 x 24 px (0.625 mm pixels).
ProbeOptions small_probe() {
  ProbeOptions o;
  o.footprint_width_mm = 20.0;
  o.depth_mm = 15.0;
  o.columns = 32;
  o.rows = 24;
  return o;
}

// 60 x 40 x 60 voxels of 0.5 mm; world x in [-15, 14.5], y (depth) in [0, 19.5], z in [0, 29.5].
Geometry small_grid() {
  Geometry g;
  g.size = {60, 40, 60};
  g.spacing_mm = Eigen::Vector3d::Constant(0.5);
  g.origin_mm = Eigen::Vector3d(-15.0, 0.0, 0.0);
  return g;
}

// Voxel value i + 2 j + k: trilinear interpolation reproduces a linear function exactly.
VolumeU8 ramp_volume() {
  VolumeU8 v(small_grid());
  for (int k = 0; k < 60; ++k)
    for (int j = 0; j < 40; ++j)
      for (int i = 0; i < 60; ++i) v.at(i, j, k) = static_cast<std::uint8_t>(i + 2 * j + k);
  return v;
}

VolumeU8 random_volume(std::uint64_t seed, const Geometry& g = small_grid()) {
  VolumeU8 v(g);
  Rng rng(seed);
  for (auto& x : v.voxels) x = static_cast<std::uint8_t>(rng.uniform_int(256));
  return v;
}

Eigen::Vector3d pixel_probe_mm(const ProbeOptions& o, int r, int c, double elevation_mm = 0.0) {
  return Eigen::Vector3d((c + 0.5) * o.footprint_width_mm / o.columns - o.footprint_width_mm / 2,
                         (r + 0.5) * o.depth_mm / o.rows, elevation_mm);
}

bool inside(const VolumeU8& v, const Eigen::Vector3d& x) {
  for (int a = 0; a < 3; ++a)
    if (x[a] < 0 || x[a] > v.geometry.size[a] - 1) return false;
  return true;
}

// Naive trilinear at a continuous index in [0, size - 1]; NaN outside.
double reference_trilinear(const VolumeU8& v, const Eigen::Vector3d& x) {
  if (!inside(v, x)) return NAN;
  int i0[3];
  double f[3];
  for (int a = 0; a < 3; ++a) {
    i0[a] = std::min(static_cast<int>(std::floor(x[a])), std::max(v.geometry.size[a] - 2, 0));
    f[a] = x[a] - i0[a];
  }
  double sum = 0;
  for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx) {
        const double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
        if (w == 0) continue;
        sum += w * v.at(i0[0] + dx, i0[1] + dy, i0[2] + dz);
      }
  return sum;
}

struct Reference {
  std::vector<double> value;  // rows x columns, NaN outside
  double coverage = 0;
};

Reference reference_render(const VolumeU8& v, const ProbeOptions& o, const Eigen::Isometry3d& pose,
                           double elevation_mm = 0.0) {
  Reference ref;
  ref.value.resize(std::size_t(o.rows) * o.columns);
  int in = 0;
  for (int r = 0; r < o.rows; ++r)
    for (int c = 0; c < o.columns; ++c) {
      const Eigen::Vector3d index = v.geometry.world_to_index(pose * pixel_probe_mm(o, r, c, elevation_mm));
      const double value = reference_trilinear(v, index);
      ref.value[r * o.columns + c] = value;
      in += !std::isnan(value);
    }
  ref.coverage = double(in) / (o.rows * o.columns);
  return ref;
}

// Poses covering the slicer's code paths: transverse and longitudinal (one-axis columns), oblique
// about the depth axis (two-axis columns), and tilted poses (general planes).
std::vector<Eigen::Isometry3d> test_poses() {
  std::vector<Eigen::Isometry3d> poses;
  for (double deg : {0.0, 90.0, 45.0, 17.0, -30.0, 135.0})
    poses.push_back(probe_pose(Eigen::Vector3d(0.3, 0.2, 14.1), deg));
  Eigen::Isometry3d tilted = probe_pose(Eigen::Vector3d(-0.4, 1.0, 15.3), 30.0);
  tilted.linear() = tilted.linear() * Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()).toRotationMatrix();
  poses.push_back(tilted);
  // Partly outside, for the column and row intervals of each path.
  poses.push_back(probe_pose(Eigen::Vector3d(10.0, 0.0, 14.1), 0.0));
  poses.push_back(probe_pose(Eigen::Vector3d(0.0, 8.0, 25.0), 45.0));
  poses.push_back(probe_pose(Eigen::Vector3d(3.0, 0.0, 27.0), 90.0));
  Eigen::Isometry3d edge = probe_pose(Eigen::Vector3d(5.0, 2.0, 25.0), 60.0);
  edge.linear() = edge.linear() * Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitX()).toRotationMatrix();
  poses.push_back(edge);
  Eigen::Isometry3d rolled = probe_pose(Eigen::Vector3d(0.7, 0.5, 12.0), 0.0);
  rolled.linear() = rolled.linear() * Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  poses.push_back(rolled);
  return poses;
}

TEST(Slicer, PixelCentersOnARampAreExact) {
  const VolumeU8 v = ramp_volume();
  const ProbeOptions o = small_probe();
  const Slicer slicer(v, o);
  std::vector<float> frame(o.rows * o.columns);
  // Transverse at (0, 0, 12): pixel (0, 0) is at x = 0.3125 - 10, y = 0.3125, z = 12 mm, i.e.
  // index (10.625, 0.625, 24): value 10.625 + 1.25 + 24.
  slicer.render(probe_pose(Eigen::Vector3d(0, 0, 12), 0.0), frame.data());
  EXPECT_NEAR(frame[0], 35.875, 1e-4);
  // Column c adds 1.25 index steps along i, row r adds 1.25 along j (x2 in value).
  EXPECT_NEAR(frame[5 * o.columns + 7], 35.875 + 7 * 1.25 + 5 * 2.5, 1e-4);
  EXPECT_NEAR(frame[23 * o.columns + 31], 35.875 + 31 * 1.25 + 23 * 2.5, 1e-4);
  // 90 degrees: image x runs along +z, elevation along -x; columns advance k by 1.25 per pixel.
  slicer.render(probe_pose(Eigen::Vector3d(1, 0, 12), 90.0), frame.data());
  // Pixel (0, 0): x = 1 mm (i = 32), y = 0.3125 (j = 0.625), z = 12 - 9.6875 (k = 4.625).
  EXPECT_NEAR(frame[0], 32 + 1.25 + 4.625, 1e-4);
  for (int c = 1; c < o.columns; ++c) EXPECT_NEAR(frame[c] - frame[c - 1], 1.25, 1e-4) << c;
  // 45 degrees: each column moves cos 45 along x and sin 45 along z (0.625 mm each way).
  slicer.render(probe_pose(Eigen::Vector3d(0, 0, 12), 45.0), frame.data());
  const double step = 1.25 * std::sqrt(0.5) * 2;  // i and k each advance 1.25 / sqrt(2)
  for (int c = 1; c < o.columns; ++c) EXPECT_NEAR(frame[c] - frame[c - 1], step, 1e-4) << c;
  const double h = std::sqrt(0.5) * (0.3125 - 10);
  EXPECT_NEAR(frame[0], (h + 15) / 0.5 + 1.25 + (12 + h) / 0.5, 1e-4);
  // uint8 output rounds to nearest.
  std::vector<std::uint8_t> u8(o.rows * o.columns);
  slicer.render(probe_pose(Eigen::Vector3d(0, 0, 12), 0.0), u8.data());
  EXPECT_EQ(u8[0], 36);  // 35.875
  EXPECT_EQ(u8[1], 37);  // 37.125
  EXPECT_EQ(u8[2], 38);  // 38.375
}

TEST(Slicer, MatchesTheNaiveReferenceForEveryPath) {
  const VolumeU8 v = random_volume(11);
  const ProbeOptions o = small_probe();
  const Slicer slicer(v, o);
  std::vector<float> frame(o.rows * o.columns);
  std::vector<std::uint8_t> u8(o.rows * o.columns);
  for (const auto& pose : test_poses()) {
    const Reference ref = reference_render(v, o, pose);
    const RenderResult result = slicer.render(pose, frame.data());
    slicer.render(pose, u8.data());
    EXPECT_NEAR(result.coverage, ref.coverage, 1e-12);
    int exact = 0;
    for (std::size_t p = 0; p < frame.size(); ++p) {
      const double expected = std::isnan(ref.value[p]) ? 0.0 : ref.value[p];
      ASSERT_NEAR(frame[p], expected, 2e-3) << "pixel " << p << "\n" << pose.matrix();
      ASSERT_LE(std::abs(int(u8[p]) - int(std::lround(expected))), 1) << "pixel " << p;
      exact += u8[p] == std::lround(expected);
    }
    EXPECT_GE(exact, int(0.99 * frame.size()));
  }
}

TEST(Slicer, NonIdentityDirectionAndOriginFollowTheGeometry) {
  Geometry g = small_grid();
  // Index axis i runs along world -x, j along +z, k along +y (a permuted, flipped scan).
  g.direction << -1, 0, 0, 0, 0, 1, 0, 1, 0;
  g.origin_mm = Eigen::Vector3d(14.5, 0.0, 0.0);
  g.size = {60, 60, 40};
  const VolumeU8 v = random_volume(5, g);
  const ProbeOptions o = small_probe();
  const Slicer slicer(v, o);
  std::vector<float> frame(o.rows * o.columns);
  for (const auto& pose : test_poses()) {
    const Reference ref = reference_render(v, o, pose);
    const RenderResult result = slicer.render(pose, frame.data());
    EXPECT_NEAR(result.coverage, ref.coverage, 1e-12);
    for (std::size_t p = 0; p < frame.size(); ++p)
      ASSERT_NEAR(frame[p], std::isnan(ref.value[p]) ? 0.0 : ref.value[p], 2e-3) << p;
  }
}

TEST(Slicer, CoverageCountsPixelsOutsideTheVolume) {
  const VolumeU8 v = random_volume(3);
  const ProbeOptions o = small_probe();
  const Slicer slicer(v, o);
  std::vector<std::uint8_t> frame(o.rows * o.columns);
  // Footprint centred on the last voxel plane in x (14.5 mm): the lateral half is outside.
  EXPECT_DOUBLE_EQ(slicer.render(probe_pose(Eigen::Vector3d(14.5, 0, 10), 0.0), frame.data()).coverage, 0.5);
  for (int r = 0; r < o.rows; ++r)
    for (int c = o.columns / 2; c < o.columns; ++c) EXPECT_EQ(frame[r * o.columns + c], 0);
  // At 90 degrees the columns run along z: centred on z = 29.5 mm, again half outside.
  EXPECT_DOUBLE_EQ(slicer.render(probe_pose(Eigen::Vector3d(0, 0, 29.5), 90.0), frame.data()).coverage, 0.5);
  // Deeper than the volume: rows below y = 19.5 mm are outside (rows 0..14 of 0.625 mm fit).
  EXPECT_NEAR(slicer.render(probe_pose(Eigen::Vector3d(0, 10.0, 10), 0.0), frame.data()).coverage, 15.0 / 24, 1e-12);
  // Entirely outside: coverage 0 and a black frame.
  EXPECT_EQ(slicer.render(probe_pose(Eigen::Vector3d(0, 0, 40), 0.0), frame.data()).coverage, 0.0);
  for (auto x : frame) ASSERT_EQ(x, 0);
  EXPECT_EQ(slicer.render(probe_pose(Eigen::Vector3d(0, 0, 40), 45.0), frame.data()).coverage, 0.0);
  // Oblique, partly outside: the count matches the reference.
  const auto pose = probe_pose(Eigen::Vector3d(10.0, 6.0, 26.0), 30.0);
  const Reference ref = reference_render(v, o, pose);
  EXPECT_GT(ref.coverage, 0.2);
  EXPECT_LT(ref.coverage, 0.8);
  EXPECT_NEAR(slicer.render(pose, frame.data()).coverage, ref.coverage, 1e-12);
}

TEST(Slicer, ElevationThicknessAveragesParallelPlanes) {
  const VolumeU8 v = random_volume(7);
  ProbeOptions thick = small_probe();
  thick.elevation_thickness_mm = 2.0;
  thick.elevation_planes = 4;
  const Slicer slab(v, thick);
  const ProbeOptions thin = small_probe();
  const Slicer plane(v, thin);
  const std::size_t n = thin.rows * thin.columns;
  std::vector<float> frame(n), single(n);
  for (const auto& pose : test_poses()) {
    const RenderResult result = slab.render(pose, frame.data());
    std::vector<double> mean(n, 0.0);
    double coverage = 0;
    for (double offset : elevation_offsets_mm(thick)) {
      Eigen::Isometry3d shifted = pose;
      shifted.translation() += offset * pose.linear().col(2);
      coverage += plane.render(shifted, single.data()).coverage / 4;
      for (std::size_t p = 0; p < n; ++p) mean[p] += single[p] / 4.0;
    }
    EXPECT_NEAR(result.coverage, coverage, 1e-12);
    for (std::size_t p = 0; p < n; ++p) ASSERT_NEAR(frame[p], mean[p], 1e-3) << p;
  }
  // A slab straddling the end of the volume in z: half its planes are outside.
  const auto edge = probe_pose(Eigen::Vector3d(0, 0, 29.5), 0.0);
  EXPECT_NEAR(slab.render(edge, frame.data()).coverage, 0.5, 1e-12);
  // Averaging smooths: the slab frame varies less than a single plane over random voxels.
  auto variance = [](const std::vector<float>& f) {
    double m = 0, s = 0;
    for (float x : f) m += x / f.size();
    for (float x : f) s += (x - m) * (x - m) / f.size();
    return s;
  };
  const auto center = probe_pose(Eigen::Vector3d(0, 0, 14.1), 0.0);
  slab.render(center, frame.data());
  plane.render(center, single.data());
  EXPECT_LT(variance(frame), 0.8 * variance(single));
}

TEST(Slicer, RotationConventionColumnsAdvanceAlongPlusZ) {
  // Value = k only: at 90 degrees brightness grows left to right, at -90 it falls.
  VolumeU8 v(small_grid());
  for (int k = 0; k < 60; ++k)
    for (int j = 0; j < 40; ++j)
      for (int i = 0; i < 60; ++i) v.at(i, j, k) = static_cast<std::uint8_t>(4 * k);
  const ProbeOptions o = small_probe();
  const Slicer slicer(v, o);
  std::vector<float> frame(o.rows * o.columns);
  slicer.render(probe_pose(Eigen::Vector3d(0, 0, 14), 90.0), frame.data());
  for (int c = 1; c < o.columns; ++c) EXPECT_GT(frame[c], frame[c - 1]);
  slicer.render(probe_pose(Eigen::Vector3d(0, 0, 14), -90.0), frame.data());
  for (int c = 1; c < o.columns; ++c) EXPECT_LT(frame[c], frame[c - 1]);
  // Transverse: constant across the image (the plane is one z).
  slicer.render(probe_pose(Eigen::Vector3d(0, 0, 14), 0.0), frame.data());
  for (float x : frame) EXPECT_NEAR(x, 4 * 28, 1e-4);
}

TEST(Slicer, BatchEqualsSingleRenders) {
  const VolumeU8 v = random_volume(9);
  const ProbeOptions o = small_probe();
  const Slicer slicer(v, o);
  auto poses = test_poses();
  poses.push_back(probe_pose(Eigen::Vector3d(0, 0, 60), 0.0));  // outside
  const std::size_t n = o.rows * o.columns;
  std::vector<std::uint8_t> single(poses.size() * n);
  std::vector<double> coverage;
  for (std::size_t i = 0; i < poses.size(); ++i)
    coverage.push_back(slicer.render(poses[i], single.data() + i * n).coverage);
  for (int threads : {1, 2}) {
    std::vector<std::uint8_t> batch(poses.size() * n, 77);
    const auto results = slicer.render_batch(poses, batch.data(), threads);
    ASSERT_EQ(results.size(), poses.size());
    EXPECT_EQ(batch, single) << threads << " threads";
    for (std::size_t i = 0; i < poses.size(); ++i) EXPECT_EQ(results[i].coverage, coverage[i]);
  }
  EXPECT_TRUE(slicer.render_batch({}, nullptr, 2).empty());
}

TEST(Slicer, LabelsUseTheNearestVoxel) {
  VolumeU8 labels(small_grid());
  for (int k = 0; k < 60; ++k)
    for (int j = 0; j < 40; ++j)
      for (int i = 0; i < 60; ++i) labels.at(i, j, k) = static_cast<std::uint8_t>((i * 7 + j * 13 + k * 29) % 251 + 1);
  const ProbeOptions o = small_probe();
  const Slicer slicer(labels, o);
  std::vector<std::uint8_t> frame(o.rows * o.columns), image(o.rows * o.columns);
  auto poses = test_poses();
  poses.push_back(probe_pose(Eigen::Vector3d(14.5, 0, 10), 0.0));  // half outside
  for (const auto& pose : poses) {
    const RenderResult result = Slicer::render_labels(labels, o, pose, frame.data());
    int in = 0;
    for (int r = 0; r < o.rows; ++r)
      for (int c = 0; c < o.columns; ++c) {
        const Eigen::Vector3d x = labels.geometry.world_to_index(pose * pixel_probe_mm(o, r, c));
        int expected = 0;
        if (inside(labels, x)) {
          ++in;
          expected = labels.at(int(std::floor(x[0] + 0.5)), int(std::floor(x[1] + 0.5)), int(std::floor(x[2] + 0.5)));
        }
        ASSERT_EQ(frame[r * o.columns + c], expected) << r << " " << c;
      }
    EXPECT_DOUBLE_EQ(result.coverage, double(in) / (o.rows * o.columns));
    // The same positions, the same coverage as the B-mode render.
    EXPECT_DOUBLE_EQ(result.coverage, slicer.render(pose, image.data()).coverage);
  }
}

TEST(Slicer, BadInputIsAnError) {
  const VolumeU8 v = random_volume(1);
  ProbeOptions o = small_probe();
  o.rows = 4;
  EXPECT_THROW(Slicer(v, o), Error);
  VolumeU8 broken = v;
  broken.voxels.pop_back();
  EXPECT_THROW(Slicer(broken, small_probe()), Error);
  VolumeU8 skewed = v;
  skewed.geometry.direction(0, 1) = 0.3;  // not orthonormal
  EXPECT_THROW(Slicer(skewed, small_probe()), Error);
  EXPECT_THROW(Slicer::render_labels(skewed, small_probe(), probe_pose(Eigen::Vector3d(0, 0, 10), 0.0),
                                     std::vector<std::uint8_t>(24 * 32).data()),
               Error);
  const Slicer slicer(v, small_probe());
  std::vector<std::uint8_t> frame(small_probe().rows * small_probe().columns);
  Eigen::Isometry3d bad = probe_pose(Eigen::Vector3d(0, 0, 10), 0.0);
  bad.translation().x() = NAN;
  EXPECT_THROW(slicer.render(bad, frame.data()), Error);
}

TEST(Slicer, SingleVoxelAxesStayInBounds) {
  // One voxel thick in z: only the exact plane z = 0 is inside.
  Geometry g = small_grid();
  g.size = {60, 40, 1};
  const VolumeU8 v = random_volume(2, g);
  const ProbeOptions o = small_probe();
  const Slicer slicer(v, o);
  std::vector<float> frame(o.rows * o.columns);
  const auto pose = probe_pose(Eigen::Vector3d(0, 0, 0), 0.0);
  const Reference ref = reference_render(v, o, pose);
  EXPECT_DOUBLE_EQ(slicer.render(pose, frame.data()).coverage, 1.0);
  for (std::size_t p = 0; p < frame.size(); ++p) ASSERT_NEAR(frame[p], ref.value[p], 2e-3);
  EXPECT_EQ(slicer.render(probe_pose(Eigen::Vector3d(0, 0, 0.1), 0.0), frame.data()).coverage, 0.0);
  // Longitudinal through that plane: no pixel centre lies exactly on z = 0.
  EXPECT_EQ(slicer.render(probe_pose(Eigen::Vector3d(0, 0, 0), 90.0), frame.data()).coverage, 0.0);
}

}  // namespace
}  // namespace ragruss::sim
