#include "ragruss/phantom/options.h"

#include <cmath>
#include <sstream>

#include "ragruss/core/error.h"
#include "ragruss/core/resources.h"

namespace ragruss::phantom {

namespace c = ragruss::config;

template <class V>
void GridOptions::fields(V& v) {
  v("spacing_mm", spacing_mm, c::Range{0.0, 5.0, true, false});
  v("half_width_mm", half_width_mm, c::between(5.0, 200.0));
  v("depth_mm", depth_mm, c::between(10.0, 200.0));
  v("above_fd_mm", above_fd_mm, c::between(10.0, 200.0));
}

template <class V>
void VesselOptions::fields(V& v) {
  v("flow_divider_z_mm", flow_divider_z_mm);
  v("cca_diameter_mm", cca_diameter_mm);
  v("cca_depth_mm", cca_depth_mm);
  v("cca_rise_mm_per_mm", cca_rise_mm_per_mm);
  v("cca_lateral_mm", cca_lateral_mm, c::between(0.0, 200.0));
  v("drift_amplitude_mm", drift_amplitude_mm);
  v("drift_wavelength_mm", drift_wavelength_mm);
  v("bulb_max_ratio", bulb_max_ratio);
  v("bulb_length_mm", bulb_length_mm);
  v("bulb_start_below_fd_mm", bulb_start_below_fd_mm);
  v("bulb_peak_fraction", bulb_peak_fraction, c::Range{0.0, 1.0, true, true});
  v("ica_diameter_ratio", ica_diameter_ratio);
  v("eca_diameter_ratio", eca_diameter_ratio);
  v("bifurcation_angle_deg", bifurcation_angle_deg);
  v("ica_angle_deg", ica_angle_deg);
  v("eca_min_angle_deg", eca_min_angle_deg, c::between(0.0, 80.0));
  v("branch_curve_mm", branch_curve_mm, c::positive());
  v("branch_blend_mm", branch_blend_mm, c::positive());
  v("ica_azimuth_deg", ica_azimuth_deg);
  v("variant_probability", variant_probability, c::unit_interval());
  v("variant_ica_azimuth_deg", variant_ica_azimuth_deg);
  v("intima_media_mm", intima_media_mm);
  v("adventitia_mm", adventitia_mm);
}

template <class V>
void JugularOptions::fields(V& v) {
  v("width_mm", width_mm);
  v("aspect", aspect);
  v("azimuth_deg", azimuth_deg);
  v("gap_mm", gap_mm);
  v("min_depth_below_fat_mm", min_depth_below_fat_mm, c::non_negative());
  v("clearance_mm", clearance_mm, c::non_negative());
  v("max_push_mm", max_push_mm, c::between(0.0, 50.0));
  v("max_turn_azimuth_deg", max_turn_azimuth_deg, c::between(-90.0, 90.0));
}

template <class V>
void ThyroidOptions::fields(V& v) {
  v("length_mm", length_mm);
  v("width_mm", width_mm);
  v("depth_mm", depth_mm);
  v("overlap_mm", overlap_mm);
  v("top_below_fd_mm", top_below_fd_mm);
  v("centre_depth_offset_mm", centre_depth_offset_mm, c::between(-20.0, 20.0));
  v("capsule_mm", capsule_mm, c::between(0.0, 3.0));
}

template <class V>
void LayerOptions::fields(V& v) {
  v("skin_mm", skin_mm);
  v("fat_mm", fat_mm);
  v("fat_undulation", fat_undulation, c::between(0.0, 0.5));
  v("fat_wavelength_x_mm", fat_wavelength_x_mm, c::positive());
  v("fat_wavelength_z_mm", fat_wavelength_z_mm, c::positive());
  v("scm_mm", scm_mm);
  v("strap_mm", strap_mm);
  v("scm_medial_extent_mm", scm_medial_extent_mm, c::between(-50.0, 50.0));
  v("scm_taper_mm", scm_taper_mm, c::positive());
  v("fascia_mm", fascia_mm);
  v("sheath_gap_mm", sheath_gap_mm, c::non_negative());
  v("septa_count", septa_count);
  v("septum_mm", septum_mm, c::non_negative());
  v("septum_amplitude", septum_amplitude, c::between(0.0, 0.5));
  v("septum_wavelength_mm", septum_wavelength_mm);
  v("septum_gap_wavelength_mm", septum_gap_wavelength_mm);
  v("septum_presence", septum_presence, c::unit_interval());
  v("vertebra_below_cca_mm", vertebra_below_cca_mm);
  v("vertebra_offset_mm", vertebra_offset_mm, c::between(-50.0, 50.0));
  v("vertebra_half_width_mm", vertebra_half_width_mm, c::positive());
  v("vertebra_curvature_per_mm", vertebra_curvature_per_mm, c::non_negative());
  v("cortex_mm", cortex_mm, c::positive());
  v("vertebra_period_mm", vertebra_period_mm);
  v("disc_mm", disc_mm, c::non_negative());
  v("longus_offset_mm", longus_offset_mm, c::between(-50.0, 50.0));
  v("longus_half_width_mm", longus_half_width_mm, c::non_negative());
  v("longus_half_height_mm", longus_half_height_mm, c::non_negative());
}

template <class V>
void EchoOptions::fields(V& v) {
  v("lumen", lumen);
  v("vein", vein);
  v("fat", fat);
  v("muscle", muscle);
  v("septum", septum);
  v("thyroid", thyroid);
  v("skin", skin);
  v("fascia", fascia);
  v("adventitia", adventitia);
  v("intima_media", intima_media);
  v("background", background);
  v("bone", bone);
  v("bone_interior", bone_interior);
}

template <class V>
void AcousticOptions::fields(V& v) {
  v("frequency_mhz", frequency_mhz, c::Range{0.0, 100.0, true, false});
  v("attenuation_db_cm_mhz", attenuation_db_cm_mhz);
  v("fluid_attenuation_db_cm_mhz", fluid_attenuation_db_cm_mhz, c::between(0.0, 100.0));
  v("bone_attenuation_db_cm_mhz", bone_attenuation_db_cm_mhz, c::between(0.0, 1000.0));
  v("tgc_compensation", tgc_compensation, c::unit_interval());
  v("psf_sigma_axial_mm", psf_sigma_axial_mm, c::Range{0.0, 10.0, true, false});
  v("psf_sigma_lateral_mm", psf_sigma_lateral_mm, c::Range{0.0, 10.0, true, false});
  v("psf_sigma_elevation_mm", psf_sigma_elevation_mm, c::Range{0.0, 10.0, true, false});
  v("psf_truncate_sigma", psf_truncate_sigma, c::between(1.0, 6.0));
  v("dynamic_range_db", dynamic_range_db);
  v("reference_echo", reference_echo, c::positive());
}

template <class V>
void WaypointOptions::fields(V& v) {
  v("footprint_width_mm", footprint_width_mm, c::positive());
  v("view_depth_mm", view_depth_mm, c::positive());
  v("scan_start_mm", scan_start_mm, c::non_negative());
  v("thyroid_visible_area_mm2", thyroid_visible_area_mm2, c::positive());
  v("divided_gap_mm", divided_gap_mm, c::positive());
  v("min_component_area_mm2", min_component_area_mm2, c::non_negative());
  v("converged_overlap", converged_overlap, c::Range{0.0, 1.0, false, true});
  v("centreline_step_mm", centreline_step_mm, c::positive());
}

template <class V>
void OutputOptions::fields(V& v) {
  v("compress", compress);
  v("compression_level", compression_level, c::between(1, 9));
  v("previews", previews);
}

template <class V>
void PhantomOptions::fields(V& v) {
  v("clip_sigma", clip_sigma, c::Range{0.0, 6.0, true, false});
  v("grid", grid);
  v("vessels", vessels);
  v("jugular", jugular);
  v("thyroid", thyroid);
  v("layers", layers);
  v("echo", echo);
  v("acoustics", acoustics);
  v("waypoints", waypoints);
  v("output", output);
}

// Explicit instantiations for the config reader and writer.
template void PhantomOptions::fields<c::detail::Reader>(c::detail::Reader&);
template void PhantomOptions::fields<c::detail::Writer>(c::detail::Writer&);

namespace {

// A range check with the full key path in the message (validate() runs at the top level).
struct Checker {
  double clip_sigma;

  static std::string num(double x) {
    std::ostringstream os;
    os << x;
    return os.str();
  }
  void finite(const std::string& key, double x) const {
    RAGRUSS_CHECK(std::isfinite(x), key << ": value must be finite");
  }
  // Uniform draws must stay within [lo, hi]; min <= max.
  void uniform(const std::string& key, const Uniform& r, double lo, double hi) const {
    finite(key + ".min", r.min);
    finite(key + ".max", r.max);
    RAGRUSS_CHECK(r.min <= r.max, key << ": min " << r.min << " is greater than max " << r.max);
    RAGRUSS_CHECK(r.min >= lo, key << ".min: value " << r.min << " is out of range: expected >= " << lo);
    RAGRUSS_CHECK(r.max <= hi, key << ".max: value " << r.max << " is out of range: expected <= " << hi);
  }
  // Normal draws (clipped at clip_sigma) must stay within [lo, hi].
  void normal(const std::string& key, const Normal& n, double lo, double hi) const {
    finite(key + ".mean", n.mean);
    finite(key + ".sd", n.sd);
    RAGRUSS_CHECK(n.sd >= 0, key << ".sd: value " << n.sd << " is out of range: expected >= 0");
    const double a = n.mean - clip_sigma * n.sd, b = n.mean + clip_sigma * n.sd;
    RAGRUSS_CHECK(a >= lo && b <= hi, key << ": mean " << n.mean << " +- " << clip_sigma << " sd (" << a << " to " << b
                                          << ") leaves the allowed range [" << lo << ", " << hi << "]");
  }
};

}  // namespace

void PhantomOptions::validate() const {
  const double inf = std::numeric_limits<double>::infinity();
  const Checker k{clip_sigma};
  const double tiny = 1e-3;
  k.normal("vessels.flow_divider_z_mm", vessels.flow_divider_z_mm, 20.0, 400.0);
  k.normal("vessels.cca_diameter_mm", vessels.cca_diameter_mm, 1.0, 20.0);
  k.uniform("vessels.cca_depth_mm", vessels.cca_depth_mm, 3.0, 100.0);
  k.uniform("vessels.cca_rise_mm_per_mm", vessels.cca_rise_mm_per_mm, -0.5, 0.5);
  k.uniform("vessels.drift_amplitude_mm", vessels.drift_amplitude_mm, 0.0, 5.0);
  k.uniform("vessels.drift_wavelength_mm", vessels.drift_wavelength_mm, 5.0, 1000.0);
  k.uniform("vessels.bulb_max_ratio", vessels.bulb_max_ratio, 1.0, 2.0);
  k.normal("vessels.bulb_length_mm", vessels.bulb_length_mm, 1.0, 60.0);
  k.uniform("vessels.bulb_start_below_fd_mm", vessels.bulb_start_below_fd_mm, 0.0, 40.0);
  k.normal("vessels.ica_diameter_ratio", vessels.ica_diameter_ratio, 0.3, 1.2);
  k.normal("vessels.eca_diameter_ratio", vessels.eca_diameter_ratio, 0.3, 1.2);
  k.normal("vessels.bifurcation_angle_deg", vessels.bifurcation_angle_deg, 5.0, 150.0);
  k.normal("vessels.ica_angle_deg", vessels.ica_angle_deg, 0.0, 80.0);
  k.uniform("vessels.ica_azimuth_deg", vessels.ica_azimuth_deg, -360.0, 360.0);
  k.uniform("vessels.variant_ica_azimuth_deg", vessels.variant_ica_azimuth_deg, -360.0, 360.0);
  k.uniform("vessels.intima_media_mm", vessels.intima_media_mm, tiny, 3.0);
  k.uniform("vessels.adventitia_mm", vessels.adventitia_mm, tiny, 3.0);

  k.normal("jugular.width_mm", jugular.width_mm, 1.0, 40.0);
  k.uniform("jugular.aspect", jugular.aspect, 0.1, 1.5);
  k.uniform("jugular.azimuth_deg", jugular.azimuth_deg, -180.0, 180.0);
  k.uniform("jugular.gap_mm", jugular.gap_mm, 0.0, 20.0);

  k.normal("thyroid.length_mm", thyroid.length_mm, 5.0, 120.0);
  k.normal("thyroid.width_mm", thyroid.width_mm, 2.0, 60.0);
  k.normal("thyroid.depth_mm", thyroid.depth_mm, 2.0, 60.0);
  k.uniform("thyroid.overlap_mm", thyroid.overlap_mm, 0.0, 10.0);
  k.uniform("thyroid.top_below_fd_mm", thyroid.top_below_fd_mm, 0.0, 200.0);

  k.uniform("layers.skin_mm", layers.skin_mm, 0.1, 10.0);
  k.uniform("layers.fat_mm", layers.fat_mm, 0.0, 40.0);
  k.uniform("layers.scm_mm", layers.scm_mm, 0.0, 40.0);
  k.uniform("layers.strap_mm", layers.strap_mm, 0.0, 20.0);
  k.uniform("layers.fascia_mm", layers.fascia_mm, 0.0, 3.0);
  k.uniform("layers.septa_count", layers.septa_count, 0.0, 20.0);
  k.uniform("layers.septum_wavelength_mm", layers.septum_wavelength_mm, 0.5, 1000.0);
  k.uniform("layers.septum_gap_wavelength_mm", layers.septum_gap_wavelength_mm, 0.5, 1000.0);
  k.uniform("layers.vertebra_below_cca_mm", layers.vertebra_below_cca_mm, 3.0, 200.0);
  k.uniform("layers.vertebra_period_mm", layers.vertebra_period_mm, 2.0, 100.0);
  RAGRUSS_CHECK(layers.disc_mm < layers.vertebra_period_mm.min,
                "layers.disc_mm: value " << layers.disc_mm << " must be less than layers.vertebra_period_mm.min ("
                                         << layers.vertebra_period_mm.min << ")");

  const struct {
    const char* key;
    const Uniform& r;
    double lo;
  } echoes[] = {{"echo.lumen", echo.lumen, 0.0},
                {"echo.vein", echo.vein, 0.0},
                {"echo.fat", echo.fat, 0.0},
                {"echo.muscle", echo.muscle, 0.0},
                {"echo.septum", echo.septum, 0.0},
                {"echo.thyroid", echo.thyroid, 0.0},
                {"echo.skin", echo.skin, 0.0},
                {"echo.fascia", echo.fascia, 0.0},
                {"echo.adventitia", echo.adventitia, 0.0},
                {"echo.intima_media", echo.intima_media, 0.0},
                {"echo.background", echo.background, 0.0},
                {"echo.bone", echo.bone, 0.0},
                {"echo.bone_interior", echo.bone_interior, 0.0}};
  for (const auto& e : echoes) k.uniform(e.key, e.r, e.lo, 1000.0);

  k.uniform("acoustics.attenuation_db_cm_mhz", acoustics.attenuation_db_cm_mhz, 0.0, 10.0);
  k.uniform("acoustics.dynamic_range_db", acoustics.dynamic_range_db, 10.0, 120.0);

  RAGRUSS_CHECK(grid.spacing_mm * 4 <= std::min(grid.half_width_mm, grid.depth_mm),
                "grid.spacing_mm: value " << grid.spacing_mm << " is too coarse for the grid extent");
  (void)inf;
}

std::filesystem::path preset_file(const std::string& preset) {
  RAGRUSS_CHECK(preset == "default" || preset == "fast",
                "unknown phantom preset \"" << preset << "\": expected default or fast");
  return find_resource("configs/phantom/" + preset + ".yaml");
}

PhantomOptions load_options(const std::string& preset, const config::Document& overlay) {
  PhantomOptions options;
  config::read(config::load_file(preset_file(preset)), options);
  config::read(overlay, options);
  return options;
}

PhantomOptions load_options(const std::string& preset, const std::string& config_file,
                            const std::vector<std::string>& sets) {
  return load_options(preset, config::load_document(config_file, sets));
}

}  // namespace ragruss::phantom
