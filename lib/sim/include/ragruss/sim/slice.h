#pragma once
// One frame of a subject at a position along the vessel, for people to look at (`ragruss slice`).
#include <Eigen/Geometry>
#include <cstdint>
#include <optional>
#include <vector>

#include "ragruss/sim/probe.h"
#include "ragruss/volume/subject.h"

namespace ragruss::sim {

struct SliceRequest {
  double z_mm = 0.0;                 // footprint centre along the vessel (world z, cranial), mm
  double rotation_deg = 0.0;         // about the probe's depth axis: 0 transverse, 90 longitudinal
  std::optional<double> lateral_mm;  // footprint centre, world x, mm; default: the first waypoint's x
};

struct SliceFrame {
  Eigen::Isometry3d probe_to_world = Eigen::Isometry3d::Identity();
  std::vector<std::uint8_t> image;   // (rows, columns) uint8 B-mode, row-major
  std::vector<std::uint8_t> labels;  // (rows, columns) uint8 label ids, row-major
  double coverage = 0.0;             // fraction of pixels inside the volume, (0, 1]
};

// The footprint centre sits at (lateral, skin, z): the skin depth is the first waypoint's y (0 in the
// phantom frame). Throws ragruss::Error when the frame lies entirely outside the volume (coverage 0),
// naming the volume's world z range.
SliceFrame slice_subject(const volume::Subject& subject, const ProbeOptions& probe, const SliceRequest& request);

}  // namespace ragruss::sim
