# `ragruss phantom` default preset: synthetic volunteers as DESIGN section 3 samples them.
# Normal draws {mean, sd} are clipped at clip_sigma sd; Uniform draws {min, max} (min == max: constant).
# World frame: x lateral (+ away from the midline), y depth (0 = skin), z cranial (0 = clavicle), mm.
# The in-class defaults of PhantomOptions equal this file (a test checks it).
clip_sigma: 2.0
grid:
  spacing_mm: 0.3          # isotropic voxels
  half_width_mm: 28.0      # x = CCA axis +- this (a 40 mm footprint fits over the lumen)
  depth_mm: 45.0           # y in [0, depth]
  above_fd_mm: 28.0        # z in [0, z_fd + this]: ICA and ECA clearly separated at the top
vessels:
  flow_divider_z_mm: {mean: 85.0, sd: 10.0}       # z_fd, within [65, 105]
  cca_diameter_mm: {mean: 6.3, sd: 0.5}
  cca_depth_mm: {min: 13.0, max: 20.0}            # centreline depth at z_fd; deeper caudally
  cca_rise_mm_per_mm: {min: 0.03, max: 0.08}      # rising toward the bifurcation
  cca_lateral_mm: 25.0
  drift_amplitude_mm: {min: 0.0, max: 0.5}        # gentle lateral sinuosity
  drift_wavelength_mm: {min: 40.0, max: 90.0}
  bulb_max_ratio: {min: 1.05, max: 1.30}          # x CCA diameter
  bulb_length_mm: {mean: 10.0, sd: 2.2}
  bulb_start_below_fd_mm: {min: 4.0, max: 10.0}
  bulb_peak_fraction: 0.4
  ica_diameter_ratio: {mean: 0.81, sd: 0.06}      # x CCA diameter
  eca_diameter_ratio: {mean: 0.75, sd: 0.06}
  bifurcation_angle_deg: {mean: 48.0, sd: 6.0}
  ica_angle_deg: {mean: 21.6, sd: 6.7}            # ICA share; ECA = the rest (>= eca_min_angle_deg)
  eca_min_angle_deg: 8.0
  branch_curve_mm: 25.0                           # branches turn parallel to the CCA over this length
  branch_blend_mm: 6.0
  ica_azimuth_deg: {min: 30.0, max: 60.0}         # 0 = lateral, 90 = posterior: posterolateral ICA
  variant_probability: 0.2                        # DESIGN: 10-30 % variant azimuth
  variant_ica_azimuth_deg: {min: 100.0, max: 160.0}  # posteromedial ICA, anterolateral ECA
  intima_media_mm: {min: 0.5, max: 0.65}
  adventitia_mm: {min: 0.3, max: 0.5}
jugular:
  width_mm: {mean: 13.0, sd: 3.0}
  aspect: {min: 0.5, max: 0.8}                    # height / width
  azimuth_deg: {min: -60.0, max: -25.0}           # anterolateral of the CCA
  gap_mm: {min: 0.0, max: 3.0}
  min_depth_below_fat_mm: 1.0
  clearance_mm: 0.3                               # from the bulb, ICA and ECA walls
  max_push_mm: 4.0                                # moved outward up to this to stay clear,
  max_turn_azimuth_deg: 30.0                      # then turned lateral up to this
thyroid:
  length_mm: {mean: 45.0, sd: 5.0}                # z
  width_mm: {mean: 17.0, sd: 3.0}                 # x
  depth_mm: {mean: 15.0, sd: 2.5}                 # y
  overlap_mm: {min: 0.0, max: 3.0}                # over the CCA medial wall
  top_below_fd_mm: {min: 20.0, max: 40.0}
  centre_depth_offset_mm: -1.0
  capsule_mm: 0.4
layers:
  skin_mm: {min: 1.5, max: 2.5}
  fat_mm: {min: 2.0, max: 6.0}
  fat_undulation: 0.15
  fat_wavelength_x_mm: 25.0
  fat_wavelength_z_mm: 40.0
  scm_mm: {min: 6.0, max: 12.0}                   # sternocleidomastoid over the CCA (nominal)
  strap_mm: {min: 2.0, max: 4.0}
  scm_medial_extent_mm: 3.0
  scm_taper_mm: 8.0
  fascia_mm: {min: 0.3, max: 0.5}
  sheath_gap_mm: 0.8
  septa_count: {min: 3.0, max: 6.0}
  septum_mm: 0.35
  septum_amplitude: 0.06
  septum_wavelength_mm: {min: 8.0, max: 20.0}
  septum_gap_wavelength_mm: {min: 6.0, max: 15.0}
  septum_presence: 0.65
  vertebra_below_cca_mm: {min: 12.0, max: 20.0}
  vertebra_offset_mm: -4.0
  vertebra_half_width_mm: 13.0
  vertebra_curvature_per_mm: 0.025
  cortex_mm: 1.5
  vertebra_period_mm: {min: 14.0, max: 17.0}
  disc_mm: 4.0
  longus_offset_mm: -6.0
  longus_half_width_mm: 7.0
  longus_half_height_mm: 3.0
echo:                                             # mean envelope amplitude, relative
  lumen: {min: 0.03, max: 0.03}
  vein: {min: 0.03, max: 0.03}
  fat: {min: 0.5, max: 0.5}
  muscle: {min: 0.7, max: 1.0}
  septum: {min: 1.8, max: 2.2}
  thyroid: {min: 1.5, max: 2.0}
  skin: {min: 2.5, max: 3.0}
  fascia: {min: 2.5, max: 3.0}
  adventitia: {min: 2.5, max: 3.0}
  intima_media: {min: 1.2, max: 1.6}
  background: {min: 0.8, max: 0.9}
  bone: {min: 5.0, max: 6.0}
  bone_interior: {min: 0.5, max: 0.5}
acoustics:
  frequency_mhz: 7.5
  attenuation_db_cm_mhz: {min: 0.5, max: 1.0}
  fluid_attenuation_db_cm_mhz: 0.18
  bone_attenuation_db_cm_mhz: 20.0
  tgc_compensation: 0.7
  psf_sigma_axial_mm: 0.2
  psf_sigma_lateral_mm: 0.4
  psf_sigma_elevation_mm: 0.7
  psf_truncate_sigma: 3.0
  dynamic_range_db: {min: 50.0, max: 60.0}
  reference_echo: 16.0
waypoints:
  footprint_width_mm: 40.0
  view_depth_mm: 40.0
  scan_start_mm: 5.0
  thyroid_visible_area_mm2: 10.0
  divided_gap_mm: 1.0
  min_component_area_mm2: 1.0
  converged_overlap: 0.25        # stage 6: ICA/ECA centre distance <= this x the sum of their radii
  centreline_step_mm: 1.0
output:
  compress: true
  compression_level: 1
  previews: true
