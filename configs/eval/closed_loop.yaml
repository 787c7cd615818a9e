# `ragruss evaluate` options (DESIGN section 9). These are the built-in defaults; pass this file (or a
# copy) with --config, override single keys with --set loop.max_steps=200. Read strictly: unknown keys,
# wrong types and out-of-range values are errors naming this file and the key.
workflow: configs/workflow/carotid.yaml   # the stage table: stage names, phases, APIs and their step sizes
probe:                                    # the virtual probe: must match the demonstrations' (configs/demos/default.yaml)
  footprint_width_mm: 40.0
  depth_mm: 40.0
  columns: 224
  rows: 224
  elevation_thickness_mm: 0.0
  elevation_planes: 1
loop:
  window_frames: 0        # the policy sees I_t and I_{t-D}, D = window_frames - 1; 0 = the bundle's (its dataset's window), 5 without one
  max_steps: 400          # policy calls per examination; reaching it ends the run (Longitudinal completed fails)
  min_coverage: 0.5       # a frame with less of its pixels inside the volume ends the run: the probe left the volume (ours)
  track_step_mm: 0.25     # the lumen-centroid track translations follow, sampled every 0.25 mm
metrics:
  duration_stages: [Examine CCA proximal, Examine CCA distal, Examine bifurcation]  # recognised / annotated steps
  recognition_stages: [Transverse scan completed, Return completed]  # pass: the first prediction lies in the region
  final_view_stage: Longitudinal scan completed   # pass: ended by stop, longitudinal final view, lumen visible
  min_lumen_share: 0.02   # "artery clearly visible": lumen pixels / frame pixels in the final view (ours)
reference: configs/eval/paper_table3.yaml   # rows printed beside ours in closed_loop.md; "" for none
plot_width_px: 900        # <mode>/<subject>/trajectory.png
plot_height_px: 420
thumbnail_px: 96          # one frame per predicted stage under the plot; 0 = none
