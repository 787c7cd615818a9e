#include <gtest/gtest.h>

#include <limits>

#include "ragruss/core/rng.h"
#include "ragruss/volume/volume.h"
#include "volume_test_util.h"

namespace ragruss::volume {
namespace {

using testing::expect_error;
using testing::rotated_geometry;

TEST(PixelType, NamesAndSizes) {
  EXPECT_STREQ(pixel_type_name(PixelType::u8), "uint8");
  EXPECT_STREQ(pixel_type_name(PixelType::i16), "int16");
  EXPECT_STREQ(pixel_type_name(PixelType::u16), "uint16");
  EXPECT_STREQ(pixel_type_name(PixelType::f32), "float32");
  EXPECT_EQ(pixel_size(PixelType::u8), 1u);
  EXPECT_EQ(pixel_size(PixelType::i16), 2u);
  EXPECT_EQ(pixel_size(PixelType::u16), 2u);
  EXPECT_EQ(pixel_size(PixelType::f32), 4u);
}

TEST(Geometry, IndexToWorldWithRotatedDirection) {
  const Geometry g = rotated_geometry(5, 6, 7);
  g.validate();
  // Column c of direction is the world direction of index axis c, scaled by that axis' spacing.
  for (int c = 0; c < 3; ++c) {
    Eigen::Vector3d e = Eigen::Vector3d::Zero();
    e[c] = 1.0;
    const Eigen::Vector3d step = g.index_to_world(e) - g.origin_mm;
    EXPECT_NEAR(step.norm(), g.spacing_mm[c], 1e-12);
    EXPECT_NEAR((step / g.spacing_mm[c] - g.direction.col(c)).norm(), 0.0, 1e-12);
  }
  Rng rng(7);
  for (int n = 0; n < 100; ++n) {
    const Eigen::Vector3d idx(rng.uniform(-3, 8), rng.uniform(-3, 8), rng.uniform(-3, 8));
    const Eigen::Vector3d back = g.world_to_index(g.index_to_world(idx));
    EXPECT_NEAR((back - idx).norm(), 0.0, 1e-9);
  }
  EXPECT_TRUE(g.contains_world(g.index_to_world(Eigen::Vector3d(3.999, 4.999, 5.999))));
  EXPECT_TRUE(g.contains_world(g.index_to_world(Eigen::Vector3d(0.001, 0.001, 0.001))));
  EXPECT_FALSE(g.contains_world(g.index_to_world(Eigen::Vector3d(4.01, 5, 6))));
  EXPECT_FALSE(g.contains_world(g.index_to_world(Eigen::Vector3d(0, -0.01, 0))));
}

TEST(Geometry, ValidateRejectsBadGrids) {
  Geometry g = rotated_geometry(4, 4, 4);
  g.size[1] = 0;
  expect_error([&] { g.validate(); }, {"size"});
  g = rotated_geometry(4, 4, 4);
  g.spacing_mm[2] = 0.0;
  expect_error([&] { g.validate(); }, {"spacing", "positive"});
  g.spacing_mm[2] = -1.0;
  expect_error([&] { g.validate(); }, {"spacing"});
  g = rotated_geometry(4, 4, 4);
  g.direction(0, 1) += 0.1;
  expect_error([&] { g.validate(); }, {"direction", "orthonormal"});
  g = rotated_geometry(4, 4, 4);
  g.origin_mm[0] = std::numeric_limits<double>::quiet_NaN();
  expect_error([&] { g.validate(); }, {"origin"});
}

TEST(Geometry, SameGrid) {
  const Geometry a = rotated_geometry(4, 5, 6);
  Geometry b = a;
  EXPECT_TRUE(a.same_grid(b));
  b.origin_mm[2] += 1e-9;
  EXPECT_TRUE(a.same_grid(b));
  b.origin_mm[2] += 1e-3;
  EXPECT_FALSE(a.same_grid(b));
  EXPECT_TRUE(a.same_grid(b, 1e-2));
  b = a;
  b.size[0] = 5;
  EXPECT_FALSE(a.same_grid(b, 1.0));
  b = a;
  b.direction = Eigen::Matrix3d::Identity();
  EXPECT_FALSE(a.same_grid(b));
}

// A linear field is reproduced exactly by trilinear interpolation.
TEST(Trilinear, ExactOnLinearFieldFloat) {
  const Geometry g = rotated_geometry(6, 7, 8);
  VolumeF32 v(g);
  auto f = [](double i, double j, double k) { return 2.5 + 1.25 * i - 0.75 * j + 0.5 * k; };
  for (int k = 0; k < 8; ++k)
    for (int j = 0; j < 7; ++j)
      for (int i = 0; i < 6; ++i) v.at(i, j, k) = static_cast<float>(f(i, j, k));
  Rng rng(11);
  for (int n = 0; n < 500; ++n) {
    const Eigen::Vector3d idx(rng.uniform(0, 5), rng.uniform(0, 6), rng.uniform(0, 7));
    EXPECT_NEAR(sample_trilinear(v, idx), f(idx.x(), idx.y(), idx.z()), 1e-4);
  }
  // The far faces are inside.
  EXPECT_NEAR(sample_trilinear(v, Eigen::Vector3d(5, 6, 7)), f(5, 6, 7), 1e-5);
  EXPECT_NEAR(sample_trilinear(v, Eigen::Vector3d(5, 2.5, 7)), f(5, 2.5, 7), 1e-5);
}

TEST(Trilinear, ExactOnLinearFieldUint8) {
  Geometry g;
  g.size = {9, 5, 4};
  VolumeU8 v(g);
  auto f = [](double i, double j, double k) { return 3.0 + 10.0 * i + 7.0 * j + 20.0 * k; };  // <= 171
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 5; ++j)
      for (int i = 0; i < 9; ++i) v.at(i, j, k) = static_cast<std::uint8_t>(f(i, j, k));
  Rng rng(12);
  for (int n = 0; n < 500; ++n) {
    const Eigen::Vector3d idx(rng.uniform(0, 8), rng.uniform(0, 4), rng.uniform(0, 3));
    EXPECT_NEAR(sample_trilinear(v, idx), f(idx.x(), idx.y(), idx.z()), 1e-3);
  }
  EXPECT_FLOAT_EQ(sample_trilinear(v, Eigen::Vector3d(2, 3, 1)), static_cast<float>(f(2, 3, 1)));
}

TEST(Trilinear, OutsideAndDegenerateAxes) {
  Geometry g;
  g.size = {4, 4, 1};  // a single slice: k must be exactly 0
  VolumeF32 v(g, 5.0f);
  v.at(3, 3, 0) = 9.0f;
  EXPECT_FLOAT_EQ(sample_trilinear(v, Eigen::Vector3d(1.5, 1.5, 0)), 5.0f);
  EXPECT_FLOAT_EQ(sample_trilinear(v, Eigen::Vector3d(3, 3, 0)), 9.0f);
  EXPECT_FLOAT_EQ(sample_trilinear(v, Eigen::Vector3d(2.5, 3, 0)), 7.0f);
  EXPECT_FLOAT_EQ(sample_trilinear(v, Eigen::Vector3d(1, 1, 0.1), -1.0f), -1.0f);
  EXPECT_FLOAT_EQ(sample_trilinear(v, Eigen::Vector3d(-0.01, 1, 0), -1.0f), -1.0f);
  EXPECT_FLOAT_EQ(sample_trilinear(v, Eigen::Vector3d(3.01, 1, 0), -1.0f), -1.0f);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FLOAT_EQ(sample_trilinear(v, Eigen::Vector3d(nan, 1, 0), -2.0f), -2.0f);
}

}  // namespace
}  // namespace ragruss::volume
