#include "ragruss/phantom/options.h"

#include <gtest/gtest.h>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/resources.h"
#include "support/test_support.h"

namespace ragruss::phantom {
namespace {

std::string emit(const PhantomOptions& o) {
  YAML::Emitter e;
  e << config::to_yaml(o);
  return e.c_str();
}

std::string error_of(const std::string& yaml) {
  return test::error_of([&] { load_options("default", config::load_string(yaml, "bad.yaml")); });
}

TEST(PhantomOptions, DefaultPresetFileEqualsInClassDefaults) {
  EXPECT_EQ(emit(load_options("default")), emit(PhantomOptions{}));
}

TEST(PhantomOptions, FastPresetIsACoarserSmallerGrid) {
  const PhantomOptions fast = load_options("fast");
  EXPECT_GT(fast.grid.spacing_mm, 0.5);
  EXPECT_LT(fast.grid.half_width_mm, PhantomOptions{}.grid.half_width_mm);
  EXPECT_GE(fast.grid.half_width_mm, 20.0);  // a 40 mm footprint still fits
  EXPECT_GE(fast.grid.depth_mm, 40.0);
  // Anatomy is unchanged.
  EXPECT_DOUBLE_EQ(fast.vessels.flow_divider_z_mm.mean, 85.0);
}

TEST(PhantomOptions, DesignDefaults) {
  const PhantomOptions o;
  EXPECT_DOUBLE_EQ(o.vessels.flow_divider_z_mm.mean, 85);
  EXPECT_DOUBLE_EQ(o.vessels.flow_divider_z_mm.mean - o.clip_sigma * o.vessels.flow_divider_z_mm.sd, 65);
  EXPECT_DOUBLE_EQ(o.vessels.flow_divider_z_mm.mean + o.clip_sigma * o.vessels.flow_divider_z_mm.sd, 105);
  EXPECT_DOUBLE_EQ(o.vessels.cca_diameter_mm.mean, 6.3);
  EXPECT_DOUBLE_EQ(o.vessels.bulb_max_ratio.max, 1.30);
  EXPECT_DOUBLE_EQ(o.vessels.ica_angle_deg.mean, 21.6);
  EXPECT_DOUBLE_EQ(o.thyroid.length_mm.mean, 45);
  EXPECT_DOUBLE_EQ(o.acoustics.frequency_mhz, 7.5);
  EXPECT_DOUBLE_EQ(o.grid.spacing_mm, 0.3);
}

TEST(PhantomOptions, UnknownKeyIsNamed) {
  const std::string e = error_of("vessels:\n  cca_diametre_mm: {mean: 6, sd: 1}\n");
  EXPECT_NE(e.find("bad.yaml"), std::string::npos) << e;
  EXPECT_NE(e.find("vessels.cca_diametre_mm"), std::string::npos) << e;
}

TEST(PhantomOptions, NegativeDiameterIsNamed) {
  const std::string e = error_of("vessels:\n  cca_diameter_mm: {mean: -6.3, sd: 0.5}\n");
  EXPECT_NE(e.find("bad.yaml"), std::string::npos) << e;
  EXPECT_NE(e.find("vessels.cca_diameter_mm"), std::string::npos) << e;
}

TEST(PhantomOptions, MinAboveMaxIsNamed) {
  const std::string e = error_of("layers:\n  fat_mm: {min: 6, max: 2}\n");
  EXPECT_NE(e.find("layers.fat_mm"), std::string::npos) << e;
  EXPECT_NE(e.find("greater than max"), std::string::npos) << e;
}

TEST(PhantomOptions, WrongTypeAndRangeAreNamed) {
  EXPECT_NE(error_of("grid:\n  spacing_mm: fine\n").find("grid.spacing_mm"), std::string::npos);
  EXPECT_NE(error_of("grid:\n  spacing_mm: -0.3\n").find("grid.spacing_mm"), std::string::npos);
  EXPECT_NE(error_of("vessels:\n  variant_probability: 1.5\n").find("vessels.variant_probability"), std::string::npos);
  EXPECT_NE(error_of("vessels:\n  bulb_length_mm: {mean: 10, sd: -1}\n").find("vessels.bulb_length_mm.sd"),
            std::string::npos);
}

TEST(PhantomOptions, SetOverridesAndUnknownPreset) {
  const PhantomOptions o = load_options("fast", "", {"grid.spacing_mm=0.7"});
  EXPECT_DOUBLE_EQ(o.grid.spacing_mm, 0.7);
  EXPECT_THROW(load_options("huge"), Error);
}

}  // namespace
}  // namespace ragruss::phantom
