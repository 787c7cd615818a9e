# `ragruss phantom --preset fast`: the default preset on a coarse, narrower grid, for tests and quick
# looks. Only the grid differs; every anatomical range is the default one (configs/phantom/default.yaml).
grid:
  spacing_mm: 0.6
  half_width_mm: 22.0
  depth_mm: 42.0
  above_fd_mm: 26.0
