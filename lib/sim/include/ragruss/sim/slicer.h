#pragma once
// The Slicer: B-mode and label frames of a volume cut by the virtual probe of probe.h at a pose
// (trilinear sampling, elevation planes averaged). Defined in slicer.cpp.
#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "ragruss/sim/probe.h"
#include "ragruss/volume/volume.h"

namespace ragruss::sim {

class Slicer {
 public:
  Slicer(const volume::VolumeU8& image, const ProbeOptions& options);

  const ProbeOptions& options() const { return options_; }
  // B-mode frame: rows x columns uint8, row-major, trilinear; outside the volume renders 0.
  // Values are rounded to nearest; with elevation planes, the mean of the planes (outside = 0).
  // Safe to call concurrently from several threads.
  RenderResult render(const Eigen::Isometry3d& probe_to_world, std::uint8_t* out) const;
  // Same frame without rounding: out holds rows x columns float32 grey levels in [0, 255].
  RenderResult render(const Eigen::Isometry3d& probe_to_world, float* out) const;
  // Label frame (nearest neighbour) of a label volume: rows x columns uint8 ids, 0 outside. Same
  // sampling positions and coverage as render() on a volume with the same grid.
  static RenderResult render_labels(const volume::VolumeU8& labels, const ProbeOptions& options,
                                    const Eigen::Isometry3d& probe_to_world, std::uint8_t* out);
  // Many frames: out holds poses.size() * rows * columns bytes (frame i at i * rows * columns),
  // each identical to render(poses[i]). threads <= 0: all cores.
  std::vector<RenderResult> render_batch(const std::vector<Eigen::Isometry3d>& poses, std::uint8_t* out,
                                         int threads) const;

 private:
  const volume::VolumeU8& image_;  // not owned: must outlive the Slicer
  ProbeOptions options_;
};

}  // namespace ragruss::sim
