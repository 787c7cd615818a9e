#pragma once
// Synthetic volunteers (DESIGN section 3): per subject, anatomy sampled from PhantomOptions, a label
// volume, a B-mode volume with speckle, attenuation, enhancement and shadowing baked in, and an
// annotation whose waypoints follow from the generated geometry. Subject i depends only on
// (options, seed, i): every structure draws from its own child stream of Rng(seed, {i}), and the
// speckle of each z slice from its own stream, so results do not depend on the thread count.
//
// Waypoints (one per workflow stage; x = lumen centroid x of that z slice, y = 0 on the skin,
// z = the centre of a voxel slice; "in view" = inside the waypoints.footprint_width_mm x
// waypoints.view_depth_mm field of view centred on the lumen centroid):
//   1 Examine CCA proximal        first z >= scan_start_mm with >= thyroid_visible_area_mm2 of
//                                 thyroid in view (the start of the scan)
//   2 Examine CCA distal          first z above 1 with no thyroid in view (margin: one voxel)
//   3 Examine bifurcation         first z >= the start of the bulb dilation
//   4 Transverse scan completed   first z above the branch point where the lumen in view is two
//                                 components (>= min_component_area_mm2 each) whose closest pixels
//                                 are >= divided_gap_mm apart (the wall between them) — beyond the
//                                 flow divider
//   5 Return to carotid bulb      the position of 4 (the return starts there)
//   6 Return completed            first z below 4 where the lumen in view is one component and the
//                                 ICA/ECA circles overlap so far (centre distance <= converged_overlap
//                                 x the sum of their radii) that it is one bulb: ICA and ECA have
//                                 converged at the bulb (between the branch point and the flow divider)
//   7 Rotate to longitudinal view the position of 6, rotation_deg 0
//   8 Longitudinal scan completed the position of 6, rotation_deg 90
// Stage regions for demonstrations follow: 1 on [z1, z2), 2 on [z2, z3), 3 on [z3, z4), 4 at and
// beyond z4; on the return 5 on (z6, z4], 6 at and below z6. The centreline is the CCA axis up to the
// branch point, then the ICA axis, caudal to cranial, every waypoints.centreline_step_mm.
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "ragruss/phantom/options.h"
#include "ragruss/volume/subject.h"
#include "ragruss/volume/volume.h"

namespace ragruss::phantom {

// Label ids written to labels.mha and named in annotation.labels. The lumens of the CCA, the bulb,
// the ICA and the ECA share `lumen`; intima-media and adventitia share `vessel_wall`.
enum Label : std::uint8_t {
  kBackground = 0,  // connective soft tissue between the named structures
  kLumen = 1,
  kVesselWall = 2,
  kIjv = 3,
  kThyroid = 4,
  kMuscle = 5,  // sternocleidomastoid, strap muscles, longus colli (septa included)
  kFat = 6,
  kSkin = 7,
  kBone = 8,    // vertebral cortex and the bone below it
  kFascia = 9,  // fascia lines, thyroid capsule
};
// (name, id) for every label, in id order.
const std::vector<std::pair<std::string, int>>& label_table();

// Everything sampled for one subject (and the few values derived from the samples), in mm and
// degrees. Written as one row of subjects.csv.
struct SubjectParameters {
  // vessels
  double flow_divider_z_mm = 0, cca_diameter_mm = 0, cca_depth_mm = 0, cca_rise_mm_per_mm = 0;
  double cca_lateral_mm = 0, drift_amplitude_mm = 0, drift_wavelength_mm = 0, drift_phase_rad = 0;
  double bulb_max_ratio = 0, bulb_length_mm = 0, bulb_start_below_fd_mm = 0;
  double ica_diameter_ratio = 0, eca_diameter_ratio = 0;
  double bifurcation_angle_deg = 0, ica_angle_deg = 0;
  double eca_angle_deg = 0;  // derived: max(bifurcation - ica, eca_min_angle_deg)
  bool variant_azimuth = false;
  double ica_azimuth_deg = 0;    // ECA = ICA + 180
  double branch_point_z_mm = 0;  // derived: where the ICA/ECA axes leave the CCA axis
  double intima_media_mm = 0, adventitia_mm = 0;
  // internal jugular vein (centre relative to the CCA axis; height may be reduced to fit under the fat)
  double ijv_width_mm = 0, ijv_aspect = 0, ijv_azimuth_deg = 0, ijv_gap_mm = 0;
  double ijv_centre_dx_mm = 0, ijv_centre_dy_mm = 0, ijv_height_mm = 0;  // derived
  // thyroid lobe (centre derived from the placement rules)
  double thyroid_length_mm = 0, thyroid_width_mm = 0, thyroid_depth_mm = 0;
  double thyroid_overlap_mm = 0, thyroid_top_below_fd_mm = 0;
  double thyroid_centre_x_mm = 0, thyroid_centre_y_mm = 0, thyroid_centre_z_mm = 0;  // derived
  // layers
  double skin_mm = 0, fat_mm = 0, fat_phase_x_rad = 0, fat_phase_z_rad = 0, scm_mm = 0, strap_mm = 0;
  double fascia_mm = 0;
  int septa_count = 0;
  double vertebra_below_cca_mm = 0, vertebra_period_mm = 0, vertebra_phase_mm = 0;
  // echogenicities
  double echo_lumen = 0, echo_vein = 0, echo_fat = 0, echo_muscle = 0, echo_septum = 0, echo_thyroid = 0;
  double echo_skin = 0, echo_fascia = 0, echo_adventitia = 0, echo_intima_media = 0, echo_background = 0;
  double echo_bone = 0, echo_bone_interior = 0;
  // acoustics
  double attenuation_db_cm_mhz = 0, dynamic_range_db = 0;

  template <class V>
  void fields(V& v);
};

// Draws the parameters of subject `index` (cheap: no voxels).
SubjectParameters sample_parameters(const PhantomOptions& options, std::uint64_t seed, std::size_t index);

// The grid of a subject: x over the CCA axis +- grid.half_width_mm, y in [0, grid.depth_mm],
// z in [0, z_fd + grid.above_fd_mm], spacing grid.spacing_mm, identity direction.
volume::Geometry subject_geometry(const PhantomOptions& options, const SubjectParameters& p);

// The label volume alone (no speckle): what generate_subject writes as labels.mha.
volume::VolumeU8 rasterise_labels(const PhantomOptions& options, const SubjectParameters& p, std::uint64_t seed,
                                  std::size_t index, int threads = 1);

struct GenerateOptions {
  int threads = 1;             // inside one subject (over z slices); <= 0: all cores
  bool keep_envelope = false;  // also return the linear envelope volume
};

struct GeneratedSubject {
  std::string id;  // "vol_000"
  SubjectParameters parameters;
  volume::VolumeU8 image;         // B-mode, uint8 after TGC and log compression
  volume::VolumeU8 labels;        // Label ids, same grid
  volume::VolumeF32 envelope;     // linear envelope amplitude before TGC and log compression (same grid;
                                  // empty unless GenerateOptions::keep_envelope). Homogeneous tissue of
                                  // echogenicity e at depth y has mean e * sqrt(pi)/2 * attenuation(y).
  volume::Annotation annotation;  // labels, 8 waypoints, centreline
};

// Generates subject `index`: parameters, labels, B-mode, waypoints. Throws Error when the options do
// not allow a waypoint (e.g. the volume ends before the branches are divided).
GeneratedSubject generate_subject(const PhantomOptions& options, std::uint64_t seed, std::size_t index,
                                  const GenerateOptions& generate = {});

// Subject folder name: "vol_" + index, three digits at least.
std::string subject_id(std::size_t index);

// Writes <dir>/{volume.mha, labels.mha, annotation.yaml, preview/stage_<n>.png} atomically. Previews
// are rendered with sim::Slicer at each stage's waypoint pose (stages 1-7 transverse, 8 longitudinal).
void write_subject(const std::filesystem::path& dir, const GeneratedSubject& subject, const PhantomOptions& options);

// One row of subjects.csv.
struct SubjectSummary {
  std::string id;
  SubjectParameters parameters;
  std::vector<volume::Waypoint> waypoints;  // in stage order
};
SubjectSummary summarize(const GeneratedSubject& subject);
// subjects.csv: a header row (subject, every SubjectParameters field, stage<n>_z_mm) and one row per subject.
std::string parameters_csv(const std::vector<SubjectSummary>& subjects);

struct PhantomRequest {
  std::filesystem::path out;  // output folder (created)
  std::size_t subjects = 1;   // >= 1
  std::uint64_t seed = 0;
  int threads = 0;     // <= 0: all cores; over subjects (inside the subject when there is one)
  std::string preset;  // recorded in the manifest
};

// The whole `ragruss phantom` step: config.yaml first, then per subject <out>/vol_NNN/, then
// subjects.csv, then manifest.json (last). Returns the manifest.
nlohmann::json run_phantom(const PhantomOptions& options, const PhantomRequest& request);

}  // namespace ragruss::phantom
