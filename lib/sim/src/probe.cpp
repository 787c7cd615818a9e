// Probe options (strict YAML) and probe poses.
#include "ragruss/sim/probe.h"

#include <cmath>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"

namespace ragruss::sim {

using config::between;
using config::non_negative;
using config::positive;

template <class V>
void ProbeOptions::fields(V& v) {
  v("footprint_width_mm", footprint_width_mm, positive());
  v("depth_mm", depth_mm, positive());
  v("columns", columns, between(8, 4096));
  v("rows", rows, between(8, 4096));
  v("elevation_thickness_mm", elevation_thickness_mm, non_negative());
  v("elevation_planes", elevation_planes, between(1, 15));
}

// Other modules embed ProbeOptions in their own options structs (demos, evaluation) and write it
// into run manifests, so the reader and writer instantiations are exported from here.
template void ProbeOptions::fields<config::detail::Reader>(config::detail::Reader&);
template void ProbeOptions::fields<config::detail::Writer>(config::detail::Writer&);

namespace {

// The file layout: everything under one `probe:` key, so errors read "probe.depth_mm".
struct ProbeFile {
  ProbeOptions probe;
  template <class V>
  void fields(V& v) {
    v("probe", probe, config::required);
  }
};

}  // namespace

ProbeOptions load_probe_options(const std::string& file) { return load_probe_options(file, {}); }

ProbeOptions load_probe_options(const std::string& file, const std::vector<std::string>& sets) {
  // A probe file is required: an empty name is a missing file here, not "every option at its default".
  ProbeFile parsed;
  config::read(file.empty() ? config::load_file(file) : config::load_document(file, sets), parsed);
  return parsed.probe;
}

void check_probe_options(const ProbeOptions& o) {
  // The same ranges as fields(), for options built in code: read them through the strict reader.
  config::Document doc = config::empty_document("probe options");
  doc.root = config::to_yaml(o);
  ProbeOptions copy;
  config::read(doc, copy);
}

Eigen::Isometry3d probe_pose(const Eigen::Vector3d& p_world, double rotation_deg) {
  RAGRUSS_CHECK(std::isfinite(rotation_deg) && p_world.allFinite(),
                "probe pose: position and rotation must be finite numbers");
  const double a = rotation_deg * M_PI / 180.0;
  // Exact values at multiples of 90 degrees keep the axis-aligned fast path exact.
  double c = std::cos(a), s = std::sin(a);
  const double quarter = rotation_deg / 90.0;
  if (std::abs(quarter) < 1e9 && quarter == std::round(quarter)) {
    const long q = ((static_cast<long>(quarter) % 4) + 4) % 4;
    c = (q == 0) ? 1.0 : (q == 2) ? -1.0 : 0.0;
    s = (q == 1) ? 1.0 : (q == 3) ? -1.0 : 0.0;
  }
  Eigen::Matrix3d r;
  r.col(0) = Eigen::Vector3d(c, 0.0, s);      // image x (lateral)
  r.col(1) = Eigen::Vector3d(0.0, 1.0, 0.0);  // image y (depth)
  r.col(2) = Eigen::Vector3d(-s, 0.0, c);     // elevation
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = r;
  pose.translation() = p_world;
  return pose;
}

std::vector<double> elevation_offsets_mm(const ProbeOptions& o) {
  if (o.elevation_thickness_mm <= 0.0 || o.elevation_planes <= 1) return {0.0};
  std::vector<double> offsets(o.elevation_planes);
  const double step = o.elevation_thickness_mm / o.elevation_planes;
  for (int e = 0; e < o.elevation_planes; ++e) offsets[e] = -0.5 * o.elevation_thickness_mm + (e + 0.5) * step;
  return offsets;
}

}  // namespace ragruss::sim
