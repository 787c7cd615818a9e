#pragma once
// Internal: the field list of SubjectParameters (one place, used by the CSV writer).
#include "ragruss/phantom/phantom.h"

namespace ragruss::phantom {

template <class V>
void SubjectParameters::fields(V& v) {
  v("flow_divider_z_mm", flow_divider_z_mm);
  v("cca_diameter_mm", cca_diameter_mm);
  v("cca_depth_mm", cca_depth_mm);
  v("cca_rise_mm_per_mm", cca_rise_mm_per_mm);
  v("cca_lateral_mm", cca_lateral_mm);
  v("drift_amplitude_mm", drift_amplitude_mm);
  v("drift_wavelength_mm", drift_wavelength_mm);
  v("drift_phase_rad", drift_phase_rad);
  v("bulb_max_ratio", bulb_max_ratio);
  v("bulb_length_mm", bulb_length_mm);
  v("bulb_start_below_fd_mm", bulb_start_below_fd_mm);
  v("ica_diameter_ratio", ica_diameter_ratio);
  v("eca_diameter_ratio", eca_diameter_ratio);
  v("bifurcation_angle_deg", bifurcation_angle_deg);
  v("ica_angle_deg", ica_angle_deg);
  v("eca_angle_deg", eca_angle_deg);
  v("variant_azimuth", variant_azimuth);
  v("ica_azimuth_deg", ica_azimuth_deg);
  v("branch_point_z_mm", branch_point_z_mm);
  v("intima_media_mm", intima_media_mm);
  v("adventitia_mm", adventitia_mm);
  v("ijv_width_mm", ijv_width_mm);
  v("ijv_aspect", ijv_aspect);
  v("ijv_azimuth_deg", ijv_azimuth_deg);
  v("ijv_gap_mm", ijv_gap_mm);
  v("ijv_centre_dx_mm", ijv_centre_dx_mm);
  v("ijv_centre_dy_mm", ijv_centre_dy_mm);
  v("ijv_height_mm", ijv_height_mm);
  v("thyroid_length_mm", thyroid_length_mm);
  v("thyroid_width_mm", thyroid_width_mm);
  v("thyroid_depth_mm", thyroid_depth_mm);
  v("thyroid_overlap_mm", thyroid_overlap_mm);
  v("thyroid_top_below_fd_mm", thyroid_top_below_fd_mm);
  v("thyroid_centre_x_mm", thyroid_centre_x_mm);
  v("thyroid_centre_y_mm", thyroid_centre_y_mm);
  v("thyroid_centre_z_mm", thyroid_centre_z_mm);
  v("skin_mm", skin_mm);
  v("fat_mm", fat_mm);
  v("fat_phase_x_rad", fat_phase_x_rad);
  v("fat_phase_z_rad", fat_phase_z_rad);
  v("scm_mm", scm_mm);
  v("strap_mm", strap_mm);
  v("fascia_mm", fascia_mm);
  v("septa_count", septa_count);
  v("vertebra_below_cca_mm", vertebra_below_cca_mm);
  v("vertebra_period_mm", vertebra_period_mm);
  v("vertebra_phase_mm", vertebra_phase_mm);
  v("echo_lumen", echo_lumen);
  v("echo_vein", echo_vein);
  v("echo_fat", echo_fat);
  v("echo_muscle", echo_muscle);
  v("echo_septum", echo_septum);
  v("echo_thyroid", echo_thyroid);
  v("echo_skin", echo_skin);
  v("echo_fascia", echo_fascia);
  v("echo_adventitia", echo_adventitia);
  v("echo_intima_media", echo_intima_media);
  v("echo_background", echo_background);
  v("echo_bone", echo_bone);
  v("echo_bone_interior", echo_bone_interior);
  v("attenuation_db_cm_mhz", attenuation_db_cm_mhz);
  v("dynamic_range_db", dynamic_range_db);
}

}  // namespace ragruss::phantom
