#pragma once
// The virtual linear probe (DESIGN section 4). Probe frame: x = image columns (lateral), y = image
// rows (depth, into tissue), z = elevation; origin at the centre of the footprint on the skin.
// Pixel (row r, column c) centre sits at x = (c + 0.5) * width/cols - width/2, y = (r + 0.5) * depth/rows.
// A pose is the isometry probe -> world (mm). Transverse view: identity rotation in the phantom frame
// (image x = world x lateral, image y = world y depth, elevation along the vessel, world z).
#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <vector>

#include "ragruss/volume/volume.h"

namespace ragruss::sim {

struct ProbeOptions {
  double footprint_width_mm = 40.0;     // lateral field of view, mm, > 0
  double depth_mm = 40.0;               // imaging depth, mm, > 0
  int columns = 224;                    // image width, px, [8, 4096]
  int rows = 224;                       // image height, px, [8, 4096]
  double elevation_thickness_mm = 0.0;  // slab thickness averaged over, mm, >= 0 (0 = one plane)
  int elevation_planes = 1;             // parallel planes averaged when thickness > 0, [1, 15]
  template <class V>
  void fields(V& v);
};

// Loads configs/probe/linear.yaml-style files (strict): a top-level `probe:` mapping holding the
// ProbeOptions fields. Unknown keys, wrong types and out-of-range values throw ragruss::Error naming
// the file and key path ("linear.yaml: probe.depth_mm: expected a number, got \"deep\"").
// `sets` are "probe.key=value" overrides applied after the file (as --set does).
ProbeOptions load_probe_options(const std::string& file);
ProbeOptions load_probe_options(const std::string& file, const std::vector<std::string>& sets);
// Throws ragruss::Error naming the field when a value is outside the documented range (for options
// built in code rather than read from a file).
void check_probe_options(const ProbeOptions& options);

// Transverse pose at footprint centre `p_world` rotated by `rotation_deg` about the probe's depth
// axis (0 = transverse, 90 = longitudinal, image x along +z).
// Sign convention ("rotation clockwise" in the workflow): a positive angle turns the image x axis
// from world +x towards world +z, i.e. R = rotation by -rotation_deg about +y (right-handed), so
// probe x = (cos a, 0, sin a), probe y = world +y, probe z = (-sin a, 0, cos a). Seen along -y (from
// deep tissue up towards the probe, lateral +x to the right) the footprint turns clockwise.
Eigen::Isometry3d probe_pose(const Eigen::Vector3d& p_world, double rotation_deg);

// Elevation offsets (probe z, mm) of the planes averaged for one frame: the centres of
// `elevation_planes` equal sub-slabs of the thickness (midpoint rule); {0} when the thickness is 0
// or there is one plane.
std::vector<double> elevation_offsets_mm(const ProbeOptions& options);

struct RenderResult {
  double coverage = 0.0;  // fraction of pixels whose sample lies inside the volume, [0, 1]
};

}  // namespace ragruss::sim
