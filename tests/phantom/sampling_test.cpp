// Sampled parameters stay within the configured ranges (DESIGN section 3) over many draws.
#include <gtest/gtest.h>

#include <cmath>

#include "ragruss/phantom/options.h"
#include "ragruss/phantom/phantom.h"

namespace ragruss::phantom {
namespace {

void in_uniform(double x, const Uniform& u, const char* name) {
  EXPECT_GE(x, u.min) << name;
  EXPECT_LE(x, u.max) << name;
}
void in_normal(double x, const Normal& n, double k, const char* name) {
  EXPECT_GE(x, n.mean - k * n.sd - 1e-9) << name;
  EXPECT_LE(x, n.mean + k * n.sd + 1e-9) << name;
}

TEST(PhantomSampling, ParametersWithinConfiguredRanges) {
  const PhantomOptions o;
  const double k = o.clip_sigma;
  const int n = 3000;
  int variants = 0;
  double sum_fd = 0, sum_ica = 0;
  for (int i = 0; i < n; ++i) {
    const SubjectParameters p = sample_parameters(o, 99, i);
    in_normal(p.flow_divider_z_mm, o.vessels.flow_divider_z_mm, k, "z_fd");
    EXPECT_GE(p.flow_divider_z_mm, 65.0);
    EXPECT_LE(p.flow_divider_z_mm, 105.0);
    in_normal(p.cca_diameter_mm, o.vessels.cca_diameter_mm, k, "cca diameter");
    in_uniform(p.cca_depth_mm, o.vessels.cca_depth_mm, "cca depth");
    in_uniform(p.cca_rise_mm_per_mm, o.vessels.cca_rise_mm_per_mm, "rise");
    in_uniform(p.drift_amplitude_mm, o.vessels.drift_amplitude_mm, "drift");
    EXPECT_LE(p.drift_amplitude_mm, 0.5);
    in_uniform(p.bulb_max_ratio, o.vessels.bulb_max_ratio, "bulb ratio");
    in_normal(p.bulb_length_mm, o.vessels.bulb_length_mm, k, "bulb length");
    in_uniform(p.bulb_start_below_fd_mm, o.vessels.bulb_start_below_fd_mm, "bulb start");
    in_normal(p.ica_diameter_ratio, o.vessels.ica_diameter_ratio, k, "ica ratio");
    in_normal(p.eca_diameter_ratio, o.vessels.eca_diameter_ratio, k, "eca ratio");
    in_normal(p.bifurcation_angle_deg, o.vessels.bifurcation_angle_deg, k, "bifurcation angle");
    in_normal(p.ica_angle_deg, o.vessels.ica_angle_deg, k, "ica angle");
    EXPECT_GE(p.eca_angle_deg, o.vessels.eca_min_angle_deg);
    EXPECT_NEAR(p.eca_angle_deg, std::max(p.bifurcation_angle_deg - p.ica_angle_deg, o.vessels.eca_min_angle_deg),
                1e-9);
    in_uniform(p.ica_azimuth_deg, p.variant_azimuth ? o.vessels.variant_ica_azimuth_deg : o.vessels.ica_azimuth_deg,
               "ica azimuth");
    variants += p.variant_azimuth;
    EXPECT_LT(p.branch_point_z_mm, p.flow_divider_z_mm);
    EXPECT_GT(p.branch_point_z_mm, p.flow_divider_z_mm - 20);
    in_uniform(p.intima_media_mm, o.vessels.intima_media_mm, "intima-media");
    in_uniform(p.adventitia_mm, o.vessels.adventitia_mm, "adventitia");
    in_normal(p.ijv_width_mm, o.jugular.width_mm, k, "ijv width");
    in_uniform(p.ijv_aspect, o.jugular.aspect, "ijv aspect");
    in_uniform(p.ijv_gap_mm, o.jugular.gap_mm, "ijv gap");
    EXPECT_GT(p.ijv_centre_dx_mm, 0) << "IJV lateral";
    EXPECT_LE(std::atan2(p.ijv_centre_dy_mm, p.ijv_centre_dx_mm) * 180 / M_PI, o.jugular.max_turn_azimuth_deg + 1e-6)
        << "IJV anterolateral, turned at most to max_turn_azimuth_deg";
    EXPECT_LE(p.ijv_height_mm, p.ijv_width_mm * o.jugular.aspect.max + 1e-9);
    in_normal(p.thyroid_length_mm, o.thyroid.length_mm, k, "thyroid length");
    in_normal(p.thyroid_width_mm, o.thyroid.width_mm, k, "thyroid width");
    in_normal(p.thyroid_depth_mm, o.thyroid.depth_mm, k, "thyroid depth");
    in_uniform(p.thyroid_overlap_mm, o.thyroid.overlap_mm, "thyroid overlap");
    in_uniform(p.thyroid_top_below_fd_mm, o.thyroid.top_below_fd_mm, "thyroid top");
    EXPECT_NEAR(p.thyroid_centre_z_mm + p.thyroid_length_mm / 2, p.flow_divider_z_mm - p.thyroid_top_below_fd_mm, 1e-9);
    EXPECT_LT(p.thyroid_centre_x_mm, p.cca_lateral_mm) << "thyroid medial to the CCA";
    in_uniform(p.skin_mm, o.layers.skin_mm, "skin");
    in_uniform(p.fat_mm, o.layers.fat_mm, "fat");
    in_uniform(p.scm_mm, o.layers.scm_mm, "scm");
    in_uniform(p.strap_mm, o.layers.strap_mm, "strap");
    EXPECT_GE(p.septa_count, 3);
    EXPECT_LE(p.septa_count, 6);
    in_uniform(p.vertebra_below_cca_mm, o.layers.vertebra_below_cca_mm, "vertebra");
    in_uniform(p.echo_muscle, o.echo.muscle, "muscle echo");
    in_uniform(p.echo_thyroid, o.echo.thyroid, "thyroid echo");
    in_uniform(p.echo_adventitia, o.echo.adventitia, "adventitia echo");
    EXPECT_GE(p.echo_bone, 5.0);
    EXPECT_DOUBLE_EQ(p.echo_lumen, 0.03);
    in_uniform(p.attenuation_db_cm_mhz, o.acoustics.attenuation_db_cm_mhz, "attenuation");
    in_uniform(p.dynamic_range_db, o.acoustics.dynamic_range_db, "dynamic range");
    sum_fd += p.flow_divider_z_mm;
    sum_ica += p.ica_angle_deg;
  }
  // The draws follow the configured distributions, not just their bounds.
  EXPECT_NEAR(sum_fd / n, 85.0, 1.0);
  EXPECT_NEAR(sum_ica / n, 21.6, 0.7);
  EXPECT_NEAR(double(variants) / n, o.vessels.variant_probability, 0.03);
}

TEST(PhantomSampling, SubjectDependsOnlyOnSeedAndIndex) {
  const PhantomOptions o;
  const SubjectParameters a = sample_parameters(o, 5, 3), b = sample_parameters(o, 5, 3);
  EXPECT_EQ(a.flow_divider_z_mm, b.flow_divider_z_mm);
  EXPECT_EQ(a.thyroid_centre_y_mm, b.thyroid_centre_y_mm);
  EXPECT_NE(sample_parameters(o, 5, 4).flow_divider_z_mm, a.flow_divider_z_mm);
  EXPECT_NE(sample_parameters(o, 6, 3).flow_divider_z_mm, a.flow_divider_z_mm);
}

TEST(PhantomSampling, ConstantRangesGiveConstants) {
  PhantomOptions o;
  o.vessels.cca_diameter_mm.sd = 0;
  o.layers.fat_mm = {4.0, 4.0};
  for (int i = 0; i < 20; ++i) {
    const SubjectParameters p = sample_parameters(o, 1, i);
    EXPECT_DOUBLE_EQ(p.cca_diameter_mm, 6.3);
    EXPECT_DOUBLE_EQ(p.fat_mm, 4.0);
  }
}

}  // namespace
}  // namespace ragruss::phantom
