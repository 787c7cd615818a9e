# Virtual linear probe (DESIGN section 4), 12L3-like: the image is the probe's field of view sampled
# at pixel centres. Read strictly by ragruss::sim::load_probe_options: unknown keys, wrong types and
# out-of-range values are errors naming this file and the key.
probe:
  # Lateral field of view (image columns), mm, > 0.
  footprint_width_mm: 40.0
  # Imaging depth from the skin (image rows), mm, > 0.
  depth_mm: 40.0
  # Image size in pixels, [8, 4096] each. 224 x 224 is the vision encoder's input size.
  columns: 224
  rows: 224
  # Elevation (slice) thickness averaged over, mm, >= 0. 0 renders the central plane only, as a
  # reconstructed sweep volume already carries the elevation blur of the acquisition.
  elevation_thickness_mm: 0.0
  # Parallel planes averaged across the thickness when it is > 0, [1, 15].
  elevation_planes: 1
