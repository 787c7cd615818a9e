#include "ragruss/sim/probe.h"

#include <gtest/gtest.h>

#include <cmath>

#include "ragruss/core/error.h"
#include "support/test_support.h"

namespace ragruss::sim {
namespace {

std::string load_error(const std::string& yaml, const std::vector<std::string>& sets = {}) {
  test::TempDir dir;
  const auto file = dir / "probe.yaml";
  test::write_text(file, yaml);
  try {
    load_probe_options(file.string(), sets);
  } catch (const Error& e) {
    const std::string message = e.what();
    // Messages name the file (or the --set override); strip the temp folder so expectations stay
    // readable.
    const std::string prefix = file.string() + ": ";
    if (message.rfind(prefix, 0) != 0) return "(not the file) " + message;
    return message.substr(prefix.size());
  }
  return "";
}

TEST(ProbeOptions, ShippedConfigHoldsTheDesignDefaults) {
  const ProbeOptions o = load_probe_options((test::source_dir() / "configs/probe/linear.yaml").string());
  EXPECT_DOUBLE_EQ(o.footprint_width_mm, 40.0);
  EXPECT_DOUBLE_EQ(o.depth_mm, 40.0);
  EXPECT_EQ(o.columns, 224);
  EXPECT_EQ(o.rows, 224);
  EXPECT_DOUBLE_EQ(o.elevation_thickness_mm, 0.0);
  EXPECT_EQ(o.elevation_planes, 1);
}

TEST(ProbeOptions, ReadsValuesKeepsDefaultsAndAppliesSets) {
  test::TempDir dir;
  test::write_text(dir / "p.yaml", "probe:\n  depth_mm: 30\n  rows: 128\n");
  const ProbeOptions o = load_probe_options((dir / "p.yaml").string(), {"probe.columns=64"});
  EXPECT_DOUBLE_EQ(o.depth_mm, 30.0);
  EXPECT_EQ(o.rows, 128);
  EXPECT_EQ(o.columns, 64);
  EXPECT_DOUBLE_EQ(o.footprint_width_mm, 40.0);
}

TEST(ProbeOptions, StrictErrorsNameFileAndKey) {
  EXPECT_EQ(load_error("probe:\n  depth_mm: deep\n"), "probe.depth_mm: expected a number, got \"deep\"");
  EXPECT_EQ(load_error("probe:\n  rows: 22.5\n"), "probe.rows: expected an integer, got \"22.5\"");
  EXPECT_NE(load_error("probe:\n  dpeth_mm: 40\n").find("probe.dpeth_mm: unknown key"), std::string::npos);
  EXPECT_NE(load_error("probe:\n  depth_mm: 40\nextra: 1\n").find("extra: unknown key"), std::string::npos);
  EXPECT_NE(load_error("probe:\n  columns: 4\n").find("probe.columns: value 4 is out of range"), std::string::npos);
  EXPECT_NE(load_error("probe:\n  depth_mm: 0\n").find("probe.depth_mm: value 0 is out of range"), std::string::npos);
  EXPECT_NE(load_error("probe:\n  elevation_thickness_mm: -1\n").find("probe.elevation_thickness_mm"),
            std::string::npos);
  EXPECT_NE(load_error("probe:\n  elevation_planes: 16\n").find("probe.elevation_planes"), std::string::npos);
  EXPECT_NE(load_error("depth_mm: 40\n").find("probe: required value is missing"), std::string::npos);
  EXPECT_NE(load_error("probe: 3\n").find("probe: expected a mapping"), std::string::npos);
  EXPECT_EQ(load_error("probe:\n  rows: 64\n", {"probe.rows=big"}),
            "(not the file) --set probe.rows=big: probe.rows: expected an integer, got \"big\"");
}

TEST(ProbeOptions, MissingFileIsAnError) { EXPECT_THROW(load_probe_options("/nonexistent/probe.yaml"), Error); }

TEST(ProbeOptions, CheckRejectsOutOfRangeValuesBuiltInCode) {
  ProbeOptions o;
  EXPECT_NO_THROW(check_probe_options(o));
  o.rows = 2;
  EXPECT_THROW(check_probe_options(o), Error);
  o = ProbeOptions{};
  o.footprint_width_mm = -1;
  EXPECT_THROW(check_probe_options(o), Error);
}

TEST(ProbePose, TransverseIsIdentityRotation) {
  const auto pose = probe_pose(Eigen::Vector3d(1, 2, 3), 0.0);
  EXPECT_TRUE(pose.linear().isApprox(Eigen::Matrix3d::Identity(), 1e-15));
  EXPECT_TRUE(pose.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
}

TEST(ProbePose, ClockwiseTurnsImageXTowardsPlusZ) {
  const auto p90 = probe_pose(Eigen::Vector3d::Zero(), 90.0);
  EXPECT_EQ(p90.linear().col(0), Eigen::Vector3d(0, 0, 1));  // exact: image x along the vessel
  EXPECT_EQ(p90.linear().col(1), Eigen::Vector3d(0, 1, 0));  // depth unchanged
  EXPECT_EQ(p90.linear().col(2), Eigen::Vector3d(-1, 0, 0));
  const auto p45 = probe_pose(Eigen::Vector3d::Zero(), 45.0);
  const double h = std::sqrt(0.5);
  EXPECT_TRUE(p45.linear().col(0).isApprox(Eigen::Vector3d(h, 0, h), 1e-12));
  // A right-handed frame at every angle, rotating about the depth axis only.
  for (double deg : {-30.0, 10.0, 37.0, 90.0, 180.0}) {
    const Eigen::Matrix3d r = probe_pose(Eigen::Vector3d::Zero(), deg).linear();
    EXPECT_NEAR(r.determinant(), 1.0, 1e-12);
    EXPECT_TRUE((r.transpose() * r).isApprox(Eigen::Matrix3d::Identity(), 1e-12));
    EXPECT_TRUE(r.col(1).isApprox(Eigen::Vector3d(0, 1, 0)));
    EXPECT_NEAR(std::atan2(r(2, 0), r(0, 0)) * 180.0 / M_PI, deg == 180.0 ? 180.0 : deg, 1e-9);
  }
  // Composition: 10 clockwise steps of 9 degrees reach the longitudinal view.
  Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
  for (int i = 0; i < 10; ++i) r = r * probe_pose(Eigen::Vector3d::Zero(), 9.0).linear();
  EXPECT_TRUE(r.isApprox(p90.linear(), 1e-12));
  EXPECT_THROW(probe_pose(Eigen::Vector3d(0, 0, NAN), 0.0), Error);
}

TEST(ProbePose, ElevationOffsetsAreSubSlabCenters) {
  ProbeOptions o;
  EXPECT_EQ(elevation_offsets_mm(o), std::vector<double>{0.0});
  o.elevation_thickness_mm = 2.0;
  EXPECT_EQ(elevation_offsets_mm(o), std::vector<double>{0.0});  // one plane: the central one
  o.elevation_planes = 4;
  const auto offsets = elevation_offsets_mm(o);
  ASSERT_EQ(offsets.size(), 4u);
  EXPECT_DOUBLE_EQ(offsets[0], -0.75);
  EXPECT_DOUBLE_EQ(offsets[1], -0.25);
  EXPECT_DOUBLE_EQ(offsets[2], 0.25);
  EXPECT_DOUBLE_EQ(offsets[3], 0.75);
}

}  // namespace
}  // namespace ragruss::sim
