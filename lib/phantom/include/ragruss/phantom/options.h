#pragma once
// Options of `ragruss phantom` (DESIGN section 3): every sampling range of the synthetic volunteers,
// the tissue echogenicities, the acoustic model and the grid. In-class defaults are the `default`
// preset (configs/phantom/default.yaml repeats them); configs/phantom/fast.yaml is a coarse grid for
// tests. Sampling: `Normal` draws are clipped at `clip_sigma` standard deviations (DESIGN: "N =
// normal clipped at 2 sigma"), `Uniform` draws are uniform in [min, max] (min == max is a constant).
//
// World frame: x lateral (+ away from the midline), y depth (0 = skin, + into the body), z cranial
// (0 = clavicle level), millimetres everywhere.
#include <filesystem>
#include <string>
#include <vector>

#include "ragruss/core/config.h"

namespace ragruss::phantom {

struct Uniform {
  double min = 0.0;
  double max = 0.0;
  template <class V>
  void fields(V& v) {
    v("min", min);
    v("max", max);
  }
};

struct Normal {
  double mean = 0.0;
  double sd = 0.0;  // >= 0
  template <class V>
  void fields(V& v) {
    v("mean", mean);
    v("sd", sd);
  }
};

struct GridOptions {
  double spacing_mm = 0.3;      // isotropic voxel spacing, mm, (0, 5]
  double half_width_mm = 28.0;  // lateral extent each side of the CCA axis, mm; >= 20 for a 40 mm footprint
  double depth_mm = 45.0;       // extent below the skin, mm, >= 10
  double above_fd_mm = 28.0;    // cranial extent beyond the flow divider, mm, >= 10 (ICA/ECA separated)
  template <class V>
  void fields(V& v);
};

struct VesselOptions {
  Normal flow_divider_z_mm{85.0, 10.0};           // z_fd, mm above the clavicle
  Normal cca_diameter_mm{6.3, 0.5};               // CCA lumen diameter, mm
  Uniform cca_depth_mm{13.0, 20.0};               // CCA centreline depth at z_fd, mm
  Uniform cca_rise_mm_per_mm{0.03, 0.08};         // depth decrease per mm toward the bifurcation
  double cca_lateral_mm = 25.0;                   // CCA axis distance from the midline, mm
  Uniform drift_amplitude_mm{0.0, 0.5};           // lateral sinuosity amplitude, mm, <= 0.5 (DESIGN)
  Uniform drift_wavelength_mm{40.0, 90.0};        // sinuosity wavelength, mm
  Uniform bulb_max_ratio{1.05, 1.30};             // bulb maximum diameter / CCA diameter
  Normal bulb_length_mm{10.0, 2.2};               // bulb length, mm
  Uniform bulb_start_below_fd_mm{4.0, 10.0};      // dilation starts this far below z_fd, mm
  double bulb_peak_fraction = 0.4;                // where along the bulb the diameter peaks, (0, 1)
  Normal ica_diameter_ratio{0.81, 0.06};          // ICA diameter / CCA diameter
  Normal eca_diameter_ratio{0.75, 0.06};          // ECA diameter / CCA diameter
  Normal bifurcation_angle_deg{48.0, 6.0};        // ICA-ECA angle, degrees
  Normal ica_angle_deg{21.6, 6.7};                // ICA share of the bifurcation angle, degrees
  double eca_min_angle_deg = 8.0;                 // ECA angle floor when the ICA share is large, degrees
  double branch_curve_mm = 25.0;                  // branches turn parallel over this length, mm, > 0
  double branch_blend_mm = 6.0;                   // CCA -> branch diameter blend length, mm, > 0
  Uniform ica_azimuth_deg{30.0, 60.0};            // ICA direction in the transverse plane: 0 = lateral (+x),
                                                  // 90 = posterior (+y); 45 = posterolateral. ECA opposite.
  double variant_probability = 0.2;               // chance of a variant azimuth, [0, 1] (DESIGN: 10-30 %)
  Uniform variant_ica_azimuth_deg{100.0, 160.0};  // variant: ICA posteromedial, ECA anterolateral
  Uniform intima_media_mm{0.5, 0.65};             // intima-media thickness, mm
  Uniform adventitia_mm{0.3, 0.5};                // adventitia thickness, mm
  template <class V>
  void fields(V& v);
};

struct JugularOptions {
  Normal width_mm{13.0, 3.0};           // IJV ellipse width, mm
  Uniform aspect{0.5, 0.8};             // height / width
  Uniform azimuth_deg{-60.0, -25.0};    // direction from the CCA axis: 0 = lateral, -90 = anterior
  Uniform gap_mm{0.0, 3.0};             // gap between the CCA adventitia and the IJV, mm
  double min_depth_below_fat_mm = 1.0;  // the IJV stays this far below the fat layer, mm
  double clearance_mm = 0.3;            // the IJV keeps this far from the bulb, ICA and ECA walls, mm
  double max_push_mm = 4.0;             // moved outward up to this to stay clear, mm
  double max_turn_azimuth_deg = 30.0;   // then turned up to this azimuth, degrees
  template <class V>
  void fields(V& v);
};

struct ThyroidOptions {
  Normal length_mm{45.0, 5.0};           // cranio-caudal axis (z), mm
  Normal width_mm{17.0, 3.0};            // lateral axis (x), mm
  Normal depth_mm{15.0, 2.5};            // antero-posterior axis (y), mm
  Uniform overlap_mm{0.0, 3.0};          // overlap with the CCA medial wall, mm
  Uniform top_below_fd_mm{20.0, 40.0};   // top of the lobe at z_fd minus this, mm
  double centre_depth_offset_mm = -1.0;  // lobe centre depth relative to the CCA axis, mm
  double capsule_mm = 0.4;               // bright capsule, mm, >= 0
  template <class V>
  void fields(V& v);
};

struct LayerOptions {
  Uniform skin_mm{1.5, 2.5};
  Uniform fat_mm{2.0, 6.0};
  double fat_undulation = 0.15;                 // relative fat thickness variation, [0, 0.5]
  double fat_wavelength_x_mm = 25.0;            // fat undulation wavelength along x, mm, > 0
  double fat_wavelength_z_mm = 40.0;            // fat undulation wavelength along z, mm, > 0
  Uniform scm_mm{6.0, 12.0};                    // sternocleidomastoid thickness over the CCA, mm (nominal)
  Uniform strap_mm{2.0, 4.0};                   // strap muscles over the thyroid, mm
  double scm_medial_extent_mm = 3.0;            // full SCM thickness up to this far medial of the CCA axis, mm
  double scm_taper_mm = 8.0;                    // SCM -> strap transition width, mm, > 0
  Uniform fascia_mm{0.3, 0.5};                  // fascia lines at the muscle boundaries, mm
  double sheath_gap_mm = 0.8;                   // muscle ends this far above the vessels and the IJV, mm
  Uniform septa_count{3.0, 6.0};                // muscle septa (rounded down), bright lines in the muscle
  double septum_mm = 0.35;                      // septum thickness, mm
  double septum_amplitude = 0.06;               // septum depth wave, fraction of the muscle thickness, [0, 0.5]
  Uniform septum_wavelength_mm{8.0, 20.0};      // septum depth wave wavelength along x, mm
  Uniform septum_gap_wavelength_mm{6.0, 15.0};  // septa are interrupted with this period along x, mm
  double septum_presence = 0.65;                // fraction of the period a septum is visible, [0, 1]
  Uniform vertebra_below_cca_mm{12.0, 20.0};    // vertebral surface below the CCA axis, mm
  double vertebra_offset_mm = -4.0;             // vertebra centre x relative to the CCA axis, mm
  double vertebra_half_width_mm = 13.0;         // lateral half-width of the bony surface, mm
  double vertebra_curvature_per_mm = 0.025;     // surface depth increase per mm^2 off centre, 1/mm
  double cortex_mm = 1.5;                       // bright cortex thickness, mm
  Uniform vertebra_period_mm{14.0, 17.0};       // vertebral level height (body + disc), mm
  double disc_mm = 4.0;                         // intervertebral disc (no bone), mm
  double longus_offset_mm = -6.0;               // longus colli centre x relative to the CCA axis, mm
  double longus_half_width_mm = 7.0;            // mm
  double longus_half_height_mm = 3.0;           // mm
  template <class V>
  void fields(V& v);
};

// Echogenicity: mean envelope amplitude relative to soft tissue (DESIGN section 3).
struct EchoOptions {
  Uniform lumen{0.03, 0.03};
  Uniform vein{0.03, 0.03};
  Uniform fat{0.5, 0.5};
  Uniform muscle{0.7, 1.0};
  Uniform septum{1.8, 2.2};
  Uniform thyroid{1.5, 2.0};
  Uniform skin{2.5, 3.0};
  Uniform fascia{2.5, 3.0};
  Uniform adventitia{2.5, 3.0};
  Uniform intima_media{1.2, 1.6};
  Uniform background{0.8, 0.9};  // connective tissue between the named structures
  Uniform bone{5.0, 6.0};        // cortex surface, >= 5
  Uniform bone_interior{0.5, 0.5};
  template <class V>
  void fields(V& v);
};

struct AcousticOptions {
  double frequency_mhz = 7.5;                 // centre frequency, MHz, > 0
  Uniform attenuation_db_cm_mhz{0.5, 1.0};    // soft tissue, dB/cm/MHz
  double fluid_attenuation_db_cm_mhz = 0.18;  // blood: less than tissue, hence enhancement below
  double bone_attenuation_db_cm_mhz = 20.0;   // bone: the shadow below it
  double tgc_compensation = 0.7;              // fraction of the tissue attenuation undone, [0, 1]
  double psf_sigma_axial_mm = 0.2;            // PSF sd along depth (y), mm, > 0
  double psf_sigma_lateral_mm = 0.4;          // PSF sd along x, mm, > 0
  double psf_sigma_elevation_mm = 0.7;        // PSF sd along z, mm, > 0
  double psf_truncate_sigma = 3.0;            // kernel radius in sd, [1, 6]
  Uniform dynamic_range_db{50.0, 60.0};       // log compression range mapped to 0..255, dB
  double reference_echo = 16.0;               // echogenicity displayed at 255 (0 dB), > 0
  template <class V>
  void fields(V& v);
};

// Waypoint rules (see phantom.h for the definitions per stage).
struct WaypointOptions {
  double footprint_width_mm = 40.0;        // probe field of view used for "in view", mm (as the probe)
  double view_depth_mm = 40.0;             // mm
  double scan_start_mm = 5.0;              // the scan never starts closer than this to z = 0, mm
  double thyroid_visible_area_mm2 = 10.0;  // stage 1 needs at least this much thyroid in view, mm^2
  double divided_gap_mm = 1.0;             // stage 4: lumen-to-lumen wall gap, mm, > 0
  double min_component_area_mm2 = 1.0;     // smaller lumen fragments are ignored, mm^2
  double converged_overlap = 0.25;         // stage 6: branch centre distance / sum of radii, [0, 1)
  double centreline_step_mm = 1.0;         // centreline sampling, mm, > 0
  template <class V>
  void fields(V& v);
};

struct OutputOptions {
  bool compress = true;       // zlib MetaImage volumes
  int compression_level = 1;  // zlib level, [1, 9]: speckle hardly compresses, so favour speed
  bool previews = true;       // preview/stage_<n>.png per subject
  template <class V>
  void fields(V& v);
};

struct PhantomOptions {
  double clip_sigma = 2.0;  // Normal draws are clipped at mean +- clip_sigma * sd, (0, 6]
  GridOptions grid;
  VesselOptions vessels;
  JugularOptions jugular;
  ThyroidOptions thyroid;
  LayerOptions layers;
  EchoOptions echo;
  AcousticOptions acoustics;
  WaypointOptions waypoints;
  OutputOptions output;
  template <class V>
  void fields(V& v);
  // Cross-field checks; messages name the key path ("vessels.bulb_length_mm.sd: ...").
  void validate() const;
};

// The shipped preset file: configs/phantom/<preset>.yaml ("default" or "fast").
std::filesystem::path preset_file(const std::string& preset);
// defaults <- preset file <- `overlay` (a --config file with --set overrides; may be empty).
// Throws Error for an unknown preset, naming the choices.
PhantomOptions load_options(const std::string& preset, const config::Document& overlay);
// Same, with the overlay read from `config_file` (if non-empty) and `sets` ("a.b=value").
PhantomOptions load_options(const std::string& preset, const std::string& config_file = "",
                            const std::vector<std::string>& sets = {});

}  // namespace ragruss::phantom
