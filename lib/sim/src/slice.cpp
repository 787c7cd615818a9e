#include "ragruss/sim/slice.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "ragruss/core/error.h"
#include "ragruss/sim/slicer.h"

namespace ragruss::sim {

namespace {

// World bounding box of the sampled region (voxel centres) along world axis `axis`.
std::pair<double, double> world_range(const volume::Geometry& g, int axis) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (int corner = 0; corner < 8; ++corner) {
    const Eigen::Vector3d index((corner & 1) ? g.size[0] - 1 : 0, (corner & 2) ? g.size[1] - 1 : 0,
                                (corner & 4) ? g.size[2] - 1 : 0);
    const double x = g.index_to_world(index)[axis];
    lo = std::min(lo, x);
    hi = std::max(hi, x);
  }
  return {lo, hi};
}

}  // namespace

SliceFrame slice_subject(const volume::Subject& subject, const ProbeOptions& probe, const SliceRequest& request) {
  const std::string who = "subject " + subject.annotation.subject;
  RAGRUSS_CHECK(std::isfinite(request.z_mm), who << ": --z must be a finite number of mm");
  RAGRUSS_CHECK(std::isfinite(request.rotation_deg), who << ": --rotation-deg must be a finite number");
  RAGRUSS_CHECK(!request.lateral_mm || std::isfinite(*request.lateral_mm), who << ": --lateral-mm must be finite");
  const volume::Waypoint& first = subject.waypoint(1);
  const double x = request.lateral_mm.value_or(first.position_mm[0]);
  const double skin_y = first.position_mm[1];

  SliceFrame frame;
  frame.probe_to_world = probe_pose(Eigen::Vector3d(x, skin_y, request.z_mm), request.rotation_deg);
  const std::size_t pixels = std::size_t(probe.rows) * probe.columns;
  frame.image.assign(pixels, 0);
  frame.labels.assign(pixels, 0);
  const Slicer slicer(subject.image, probe);
  frame.coverage = slicer.render(frame.probe_to_world, frame.image.data()).coverage;
  if (frame.coverage <= 0.0) {
    const auto [z_lo, z_hi] = world_range(subject.image.geometry, 2);
    const auto [x_lo, x_hi] = world_range(subject.image.geometry, 0);
    RAGRUSS_FAIL(who << ": the probe at x = " << x << " mm, z = " << request.z_mm << " mm, rotation "
                     << request.rotation_deg << " deg sees nothing of the volume (coverage 0); the volume spans z "
                     << z_lo << " .. " << z_hi << " mm, x " << x_lo << " .. " << x_hi << " mm");
  }
  Slicer::render_labels(subject.labels, probe, frame.probe_to_world, frame.labels.data());
  return frame;
}

}  // namespace ragruss::sim
