#pragma once
// The virtual linear probe (DESIGN section 4). Probe frame: x = image columns (lateral), y = image
// rows (depth, into tissue), z = elevation; origin at the centre of the footprint on the skin.
// Pixel (row r, column c) centre sits at x = (c + 0.5) * width/cols - width/2, y = (r + 0.5) * depth/rows.
// A pose is the isometry probe -> world (mm). Transverse view: identity rotation in the phantom frame
// (image x = world x lateral, image y = world y depth, elevation along the vessel, world z).
#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "ragruss/volume/volume.h"

namespace ragruss::sim {

struct ProbeOptions {
  double footprint_width_mm = 40.0;    // lateral field of view, mm, > 0
  double depth_mm = 40.0;              // imaging depth, mm, > 0
  int columns = 224;                   // image width, px, [8, 4096]
  int rows = 224;                      // image height, px, [8, 4096]
  double elevation_thickness_mm = 0.0; // slab thickness averaged over, mm, >= 0 (0 = one plane)
  int elevation_planes = 1;            // parallel planes averaged when thickness > 0, [1, 15]
  template <class V>
  void fields(V& v);
};

// Loads configs/probe/linear.yaml-style files (strict).
ProbeOptions load_probe_options(const std::string& file);

// Transverse pose at footprint centre `p_world` rotated by `rotation_deg` about the probe's depth
// axis (0 = transverse, 90 = longitudinal, image x along +z).
Eigen::Isometry3d probe_pose(const Eigen::Vector3d& p_world, double rotation_deg);

struct RenderResult {
  double coverage = 0.0;  // fraction of pixels whose sample lies inside the volume, [0, 1]
};

class Slicer {
 public:
  Slicer(const volume::VolumeU8& image, const ProbeOptions& options);

  const ProbeOptions& options() const { return options_; }
  // B-mode frame: rows x columns uint8, row-major, trilinear; outside the volume renders 0.
  RenderResult render(const Eigen::Isometry3d& probe_to_world, std::uint8_t* out) const;
  // Label frame (nearest neighbour) of a label volume on the same grid.
  static RenderResult render_labels(const volume::VolumeU8& labels, const ProbeOptions& options,
                                    const Eigen::Isometry3d& probe_to_world, std::uint8_t* out);
  // Many frames: out holds poses.size() * rows * columns bytes. threads <= 0: all cores.
  std::vector<RenderResult> render_batch(const std::vector<Eigen::Isometry3d>& poses, std::uint8_t* out,
                                         int threads) const;

 private:
  const volume::VolumeU8& image_;
  ProbeOptions options_;
};

}  // namespace ragruss::sim
