# `ragruss demos` options (DESIGN section 5). These are the built-in defaults; pass this file (or a
# copy) with --config, override single keys with --set expert.complete_scans=1. Read strictly:
# unknown keys, wrong types and out-of-range values are errors naming this file and the key.
workflow: configs/workflow/carotid.yaml   # the stage table: stage names, phases, APIs and their step sizes
probe:                                    # the virtual probe (as configs/probe/linear.yaml)
  footprint_width_mm: 40.0
  depth_mm: 40.0
  columns: 224
  rows: 224
  elevation_thickness_mm: 0.0
  elevation_planes: 1
expert:
  complete_scans: 3          # per subject: forward, return, rotation, longitudinal
  forward_beyond_mm: 4.0     # the forward scan continues this far past the stage-4 waypoint, mm (the return then has a few stage-5 frames)
  return_beyond_steps: 0      # (ours) the return goes on this many steps past its first converged frame before rotating (0: the paper's expert)
  longitudinal_frames: 4     # frames held at the longitudinal view after the rotation
  start_jitter_mm: 0.5       # each scan starts within +-0.5 mm of the first waypoint (along the scan)
  track_step_mm: 0.25        # the lumen-centroid track the probe follows is sampled every 0.25 mm
  max_steps: 2000            # safety limit per phase
  perturbation:              # per step, uniform
    along_mm: 0.3            # +-0.3 mm along the scan direction
    lateral_mm: 0.2          # +-0.2 mm laterally
    mode: per_pose           # (ours) the paper: perturbations "added to the motion commands"; per_pose (each pose drawn around the nominal one) | accumulated (each draw added to the step command: a random walk)
    max_lateral_mm: 1.0      # (ours) accumulated only: the lateral error is clamped to +-1 mm (the expert keeps the artery centred)
  short_scans:               # extra scans over the under-represented stages, assigned in turn
    count: 20
    stages: [Transverse scan completed, Return completed, Longitudinal scan completed]
    steps_before: 6          # frames kept before the target stage's first frame
    steps_after: 5           # frames kept after it (clipped at the end of the trajectory); 6/5 put 32 default phantoms near the paper's 15,459 windows
    jitter_steps: 3          # each end moves out by 0..3 extra frames
deflate_level: 1             # zlib level of the images in frames.h5, [1, 9]; speckle compresses ~0.7x at any level, 1 is fastest
plot_width_px: 900           # trajectory.png
plot_height_px: 420
