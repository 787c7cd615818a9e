#include "ragruss/demo/expert.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/rng.h"
#include "ragruss/sim/slicer.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::demo {

using config::at_least;
using config::between;
using config::non_negative;
using config::positive;

template <class V>
void PerturbationOptions::fields(V& v) {
  v("along_mm", along_mm, non_negative());
  v("lateral_mm", lateral_mm, non_negative());
  v("mode", mode, config::one_of({"per_pose", "accumulated"}));
  v("max_lateral_mm", max_lateral_mm, non_negative());
}

template <class V>
void ShortScanOptions::fields(V& v) {
  v("count", count, between(0, 1000));
  v("stages", stages);
  v("steps_before", steps_before, between(0, 1000));
  v("steps_after", steps_after, between(0, 1000));
  v("jitter_steps", jitter_steps, between(0, 1000));
}

template <class V>
void ExpertOptions::fields(V& v) {
  v("complete_scans", complete_scans, between(0, 100));
  v("forward_beyond_mm", forward_beyond_mm, non_negative());
  v("return_beyond_steps", return_beyond_steps, between(0, 100));
  v("longitudinal_frames", longitudinal_frames, between(0, 1000));
  v("start_jitter_mm", start_jitter_mm, non_negative());
  v("track_step_mm", track_step_mm, positive());
  v("max_steps", max_steps, between(1, 100000));
  v("perturbation", perturbation);
  v("short_scans", short_scans);
}

template <class V>
void DemosOptions::fields(V& v) {
  v("workflow", workflow);
  v("probe", probe);
  v("expert", expert);
  v("deflate_level", deflate_level, between(1, 9));
  v("plot_width_px", plot_width_px, between(200, 8000));
  v("plot_height_px", plot_height_px, between(150, 8000));
}

// Instantiated for the strict reader/writer so that other modules (the evaluator) can embed these.
template void ExpertOptions::fields<config::detail::Reader>(config::detail::Reader&);
template void ExpertOptions::fields<config::detail::Writer>(config::detail::Writer&);
template void DemosOptions::fields<config::detail::Reader>(config::detail::Reader&);
template void DemosOptions::fields<config::detail::Writer>(config::detail::Writer&);

bool lumen_centroid_offset_mm(const std::uint8_t* labels, const sim::ProbeOptions& probe, int lumen_label,
                              double& offset_mm) {
  double sum_c = 0.0;
  long count = 0;
  for (int r = 0; r < probe.rows; ++r) {
    const std::uint8_t* row = labels + static_cast<std::size_t>(r) * probe.columns;
    for (int c = 0; c < probe.columns; ++c)
      if (row[c] == lumen_label) {
        sum_c += c;
        ++count;
      }
  }
  if (count == 0) return false;
  const double pixel_mm = probe.footprint_width_mm / probe.columns;
  offset_mm = (sum_c / count + 0.5) * pixel_mm - probe.footprint_width_mm / 2.0;
  return true;
}

LumenShape lumen_shape(const std::uint8_t* labels, const sim::ProbeOptions& probe, int lumen_label) {
  const int rows = probe.rows, cols = probe.columns;
  const double px = probe.footprint_width_mm / cols, py = probe.depth_mm / rows;
  LumenShape shape;
  // Components by flood fill; moments of all lumen pixels in mm.
  std::vector<int> component(static_cast<std::size_t>(rows) * cols, -1);
  std::vector<std::vector<int>> members;  // pixel indices per component
  double n = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
  std::vector<int> stack;
  for (int start = 0; start < rows * cols; ++start) {
    if (labels[start] != lumen_label || component[static_cast<std::size_t>(start)] >= 0) continue;
    const int id = static_cast<int>(members.size());
    members.emplace_back();
    component[static_cast<std::size_t>(start)] = id;
    stack.assign(1, start);
    while (!stack.empty()) {
      const int p = stack.back();
      stack.pop_back();
      members[static_cast<std::size_t>(id)].push_back(p);
      const int r = p / cols, c = p % cols;
      const double x = (c + 0.5) * px, y = (r + 0.5) * py;
      n += 1;
      sx += x;
      sy += y;
      sxx += x * x;
      syy += y * y;
      sxy += x * y;
      const int next[4][2] = {{r - 1, c}, {r + 1, c}, {r, c - 1}, {r, c + 1}};
      for (const auto& q : next) {
        if (q[0] < 0 || q[0] >= rows || q[1] < 0 || q[1] >= cols) continue;
        const int k = q[0] * cols + q[1];
        if (labels[k] == lumen_label && component[static_cast<std::size_t>(k)] < 0) {
          component[static_cast<std::size_t>(k)] = id;
          stack.push_back(k);
        }
      }
    }
  }
  shape.components = static_cast<int>(members.size());
  shape.area_mm2 = static_cast<float>(n * px * py);
  if (n == 0) return shape;
  const double mx = sx / n, my = sy / n;
  const double cxx = sxx / n - mx * mx + px * px / 12.0, cyy = syy / n - my * my + py * py / 12.0,
               cxy = sxy / n - mx * my;
  const double half_trace = 0.5 * (cxx + cyy), root = std::sqrt(0.25 * (cxx - cyy) * (cxx - cyy) + cxy * cxy);
  shape.elongation = static_cast<float>(std::sqrt((half_trace + root) / std::max(half_trace - root, 1e-12)));
  if (members.size() >= 2) {
    std::sort(members.begin(), members.end(), [](const auto& a, const auto& b) { return a.size() > b.size(); });
    // Nearest pair among the boundary pixels of the two largest components.
    auto boundary = [&](const std::vector<int>& m) {
      std::vector<std::pair<double, double>> b;
      for (int p : m) {
        const int r = p / cols, c = p % cols;
        const bool edge = r == 0 || r == rows - 1 || c == 0 || c == cols - 1 || labels[p - cols] != lumen_label ||
                          labels[p + cols] != lumen_label || labels[p - 1] != lumen_label ||
                          labels[p + 1] != lumen_label;
        if (edge) b.emplace_back((c + 0.5) * px, (r + 0.5) * py);
      }
      return b;
    };
    const auto a = boundary(members[0]), b = boundary(members[1]);
    double best = std::numeric_limits<double>::infinity();
    for (const auto& [ax, ay] : a)
      for (const auto& [bx, by] : b) best = std::min(best, (ax - bx) * (ax - bx) + (ay - by) * (ay - by));
    shape.gap_mm = static_cast<float>(std::sqrt(best));
  }
  return shape;
}

namespace {

Eigen::Vector3d to_vec(const std::array<double, 3>& a) { return Eigen::Vector3d(a[0], a[1], a[2]); }

// Offset of the lumen centroid along the probe's lateral axis at footprint centre p (rotation 0).
bool centroid_at(const volume::Subject& subject, const sim::ProbeOptions& probe, int lumen, const Eigen::Vector3d& p,
                 std::vector<std::uint8_t>& buffer, Eigen::Vector3d& centered) {
  const Eigen::Isometry3d pose = sim::probe_pose(p, 0.0);
  buffer.resize(static_cast<std::size_t>(probe.rows) * probe.columns);
  sim::Slicer::render_labels(subject.labels, probe, pose, buffer.data());
  double offset = 0.0;
  if (!lumen_centroid_offset_mm(buffer.data(), probe, lumen, offset)) return false;
  centered = p + pose.linear().col(0) * offset;
  return true;
}

}  // namespace

LumenTrack::LumenTrack(const volume::Subject& subject, const StageRegions& regions, const sim::ProbeOptions& probe,
                       double start_mm, double end_mm, double track_step_mm)
    : axis_(regions.scan_axis.normalized()), start_mm_(start_mm), step_mm_(track_step_mm) {
  RAGRUSS_CHECK(track_step_mm > 0 && end_mm >= start_mm, "lumen track: bad range");
  const int lumen = subject.label_id("lumen");
  std::vector<std::uint8_t> buffer;
  for (int s = 1; s <= regions.stage_count(); ++s) {
    const volume::Waypoint& w = subject.waypoint(s);
    Eigen::Vector3d refined;
    RAGRUSS_CHECK(centroid_at(subject, probe, lumen, to_vec(w.position_mm), buffer, refined),
                  "subject " << subject.annotation.subject << ": the slice through the waypoint of stage " << s << " \""
                             << w.stage << "\" shows no lumen (label " << lumen
                             << "); the waypoint must lie over the artery");
    refined_.push_back(refined);
  }
  // Knots of the interpolation between refined waypoints: one per distinct position along the scan.
  std::vector<Eigen::Vector3d> knots = refined_;
  std::sort(knots.begin(), knots.end(),
            [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) { return axis_.dot(a) < axis_.dot(b); });
  knots.erase(std::unique(knots.begin(), knots.end(),
                          [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
                            return std::abs(axis_.dot(a) - axis_.dot(b)) < 1e-9;
                          }),
              knots.end());
  auto interpolate = [&](double t) {
    Eigen::Vector3d p;
    if (t <= axis_.dot(knots.front())) {
      p = knots.front();
    } else if (t >= axis_.dot(knots.back())) {
      p = knots.back();
    } else {
      std::size_t i = 1;
      while (axis_.dot(knots[i]) < t) ++i;
      const double a = axis_.dot(knots[i - 1]), b = axis_.dot(knots[i]);
      const double u = (t - a) / (b - a);
      p = (1.0 - u) * knots[i - 1] + u * knots[i];
    }
    return Eigen::Vector3d(p + axis_ * (t - axis_.dot(p)));
  };
  // Re-centred on the lumen at every track sample: the probe follows the vessel's lateral drift.
  const int n = static_cast<int>(std::floor((end_mm - start_mm) / track_step_mm)) + 2;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d base = interpolate(start_mm + i * track_step_mm);
    Eigen::Vector3d centered;
    track_.push_back(centroid_at(subject, probe, lumen, base, buffer, centered) ? centered : base);
  }
}

Eigen::Vector3d LumenTrack::center_at(double position_mm) const {
  const double u = (position_mm - start_mm_) / step_mm_;
  Eigen::Vector3d p;
  if (u <= 0) {
    p = track_.front();
  } else if (u >= static_cast<double>(track_.size() - 1)) {
    p = track_.back();
  } else {
    const std::size_t i = static_cast<std::size_t>(std::floor(u));
    const double f = u - i;
    p = (1.0 - f) * track_[i] + f * track_[i + 1];
  }
  return p + axis_ * (position_mm - axis_.dot(p));
}

namespace {

int last_stage_of(const StageRegions& r, MotionPhase phase) {
  int last = 0;
  for (int s = 1; s <= r.stage_count(); ++s)
    if (r.stage_phase[s - 1] == phase) last = s;
  return last;
}

}  // namespace

std::vector<PlannedStep> plan_complete_scan(const LumenTrack& track, const StageRegions& regions,
                                            const workflow::Workflow& wf, const ExpertOptions& o, std::uint64_t seed,
                                            std::uint64_t subject_index, std::uint64_t scan_index) {
  const Rng base(seed, {subject_index, scan_index});
  Rng start_rng = base.child(1);
  Rng step_rng = base.child(2);
  const Eigen::Vector3d lateral(1.0, 0.0, 0.0);  // probe x at rotation 0 (sim::probe_pose)
  const PerturbationOptions& perturb = o.perturbation;
  RAGRUSS_CHECK(perturb.mode == "per_pose" || perturb.mode == "accumulated",
                "expert.perturbation.mode: unknown mode \"" << perturb.mode << "\" (expected per_pose or accumulated)");
  const bool accumulated = perturb.mode == "accumulated";
  double side_error_mm = 0.0;  // accumulated: the lateral error carried from step to step
  std::vector<PlannedStep> steps;

  // One probe pose at the commanded position `pos_mm` along the scan. Accumulated: the draw is added
  // to the command itself (pos_mm moves), so the loops below test the probe's actual position.
  auto emit = [&](double& pos_mm, double rotation_deg, MotionPhase phase) {
    const double along_draw = step_rng.uniform(-perturb.along_mm, perturb.along_mm);
    const double side_draw = step_rng.uniform(-perturb.lateral_mm, perturb.lateral_mm);
    double along = pos_mm + along_draw, side = side_draw;
    if (accumulated) {
      pos_mm = along;
      side_error_mm = std::clamp(side_error_mm + side_draw, -perturb.max_lateral_mm, perturb.max_lateral_mm);
      side = side_error_mm;
    }
    PlannedStep s;
    s.position_mm = track.center_at(along) + lateral * side;
    s.rotation_deg = rotation_deg;
    s.phase = phase;
    s.stage = stage_at(regions, {regions.position_mm(s.position_mm), rotation_deg, phase});
    steps.push_back(s);
    return s.stage;
  };

  const int first_fwd = regions.first_stage(MotionPhase::forward);
  const int last_fwd = last_stage_of(regions, MotionPhase::forward);
  const int last_ret = last_stage_of(regions, MotionPhase::return_);
  RAGRUSS_CHECK(first_fwd && last_ret,
                "workflow " << wf.spec().name << ": expert scans need forward and return stages");

  // Forward: from the first waypoint to beyond the waypoint that ends the forward phase.
  const workflow::ApiSpec& fwd = wf.next_api(first_fwd);
  const int dir = fwd.direction;
  double pos = regions.start_mm[first_fwd - 1] + start_rng.uniform(-o.start_jitter_mm, o.start_jitter_mm);
  const double end = regions.start_mm[last_fwd - 1] + dir * o.forward_beyond_mm;
  for (int k = 0; dir * (pos - end) <= 0.0; ++k) {
    RAGRUSS_CHECK(k < o.max_steps, "forward scan exceeds expert.max_steps = " << o.max_steps);
    emit(pos, 0.0, MotionPhase::forward);
    pos += dir * (k == 0 ? fwd.first_step_mm : fwd.step_mm);
  }
  // Back to the last emitted frame's command (accumulated: its actual position).
  pos -= dir * (steps.size() == 1 ? fwd.first_step_mm : fwd.step_mm);

  // Return: the last forward stage's API (tracking backward: 2 mm, then 1.5 mm) until converged.
  const workflow::ApiSpec& back = wf.next_api(last_fwd);
  for (int k = 0;; ++k) {
    RAGRUSS_CHECK(k < o.max_steps, "return scan exceeds expert.max_steps = "
                                       << o.max_steps << " without reaching the stage-" << last_ret << " waypoint");
    pos += back.direction * (k == 0 ? back.first_step_mm : back.step_mm);
    if (emit(pos, 0.0, MotionPhase::return_) == last_ret) break;
  }
  for (int k = 0; k < o.return_beyond_steps; ++k) {  // on past the converged bulb (ExpertOptions)
    pos += back.direction * back.step_mm;
    emit(pos, 0.0, MotionPhase::return_);
  }

  // Rotation: the return-completed stage's API (rotation clockwise) in steps to max_deg.
  if (regions.first_stage(MotionPhase::rotation)) {
    const workflow::ApiSpec& rot = wf.next_api(last_ret);
    RAGRUSS_CHECK(rot.motion == "rotate", "workflow " << wf.spec().name << ": stage " << last_ret
                                                      << " is followed by API \"" << rot.name << "\", not a rotation");
    const int n_rot = static_cast<int>(std::ceil(rot.max_deg / rot.step_deg - 1e-9));
    for (int k = 1; k <= n_rot; ++k) emit(pos, std::min(rot.max_deg, k * rot.step_deg), MotionPhase::rotation);
    if (regions.first_stage(MotionPhase::longitudinal))
      for (int k = 0; k < o.longitudinal_frames; ++k) emit(pos, rot.max_deg, MotionPhase::longitudinal);
  }
  return steps;
}

SubjectFrames make_subject_demos(const volume::Subject& subject, const workflow::Workflow& wf,
                                 const sim::ProbeOptions& probe, const ExpertOptions& o, std::uint64_t seed,
                                 std::uint64_t subject_index) {
  const std::string who = "subject " + subject.annotation.subject;
  const StageRegions regions = StageRegions::from_annotation(subject.annotation, wf);
  std::vector<int> targets;
  for (const auto& name : o.short_scans.stages) {
    const int s = wf.find_stage(name);
    RAGRUSS_CHECK(s > 0,
                  "expert.short_scans.stages: unknown stage \"" << name << "\" (known: " << wf.stage_list() << ")");
    targets.push_back(s);
  }
  RAGRUSS_CHECK(o.short_scans.count == 0 || !targets.empty(),
                "expert.short_scans.stages: empty, but short_scans.count is " << o.short_scans.count);

  // The track covers every position a scan can reach, with a margin for jitter and perturbation.
  const auto [lo_it, hi_it] = std::minmax_element(regions.start_mm.begin(), regions.start_mm.end());
  const double margin = o.start_jitter_mm + o.perturbation.along_mm + o.forward_beyond_mm + 5.0;
  const LumenTrack track(subject, regions, probe, *lo_it - margin, *hi_it + margin, o.track_step_mm);

  SubjectFrames out;
  out.subject = subject.annotation.subject;
  out.rows = probe.rows;
  out.columns = probe.columns;
  for (int s = 1; s <= wf.stage_count(); ++s) out.stage_names.push_back(wf.stage(s).name);
  for (const auto& a : wf.apis()) out.api_names.push_back(a.name);

  auto add_scan = [&](const std::vector<PlannedStep>& steps, std::size_t lo, std::size_t hi, const std::string& kind,
                      int target) {
    ScanInfo info;
    info.id = static_cast<int>(out.scans.size());
    info.kind = kind;
    info.target_stage = target;
    info.first_frame = static_cast<int>(out.frames.size());
    info.frame_count = static_cast<int>(hi - lo);
    info.offset_steps = static_cast<int>(lo);
    for (std::size_t i = lo; i < hi; ++i) {
      const PlannedStep& p = steps[i];
      FrameRecord r;
      r.scan = info.id;
      r.step = static_cast<int>(i - lo);
      const Eigen::Isometry3d pose = sim::probe_pose(p.position_mm, p.rotation_deg);
      const Eigen::Matrix4d m = pose.matrix();
      for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b) r.probe_to_world[a * 4 + b] = m(a, b);
      r.position_mm = {p.position_mm.x(), p.position_mm.y(), p.position_mm.z()};
      r.rotation_deg = p.rotation_deg;
      r.stage = p.stage;
      r.next_api = next_api_index(wf, p.stage);
      r.phase = p.phase;
      out.frames.push_back(r);
    }
    out.scans.push_back(info);
  };

  std::uint64_t scan_index = 0;
  for (int c = 0; c < o.complete_scans; ++c, ++scan_index) {
    const auto steps = plan_complete_scan(track, regions, wf, o, seed, subject_index, scan_index);
    add_scan(steps, 0, steps.size(), "complete", 0);
  }
  for (int j = 0; j < o.short_scans.count; ++j, ++scan_index) {
    const int target = targets[j % targets.size()];
    const auto steps = plan_complete_scan(track, regions, wf, o, seed, subject_index, scan_index);
    std::size_t center = steps.size();
    for (std::size_t i = 0; i < steps.size(); ++i)
      if (steps[i].stage == target) {
        center = i;
        break;
      }
    RAGRUSS_CHECK(center < steps.size(), who << ": short scan " << j << ": the expert trajectory never reaches stage "
                                             << target << " \"" << wf.stage(target).name << "\"");
    Rng cut(Rng(seed, {subject_index, scan_index}).child(3));
    const std::size_t before = o.short_scans.steps_before + cut.uniform_int(o.short_scans.jitter_steps + 1);
    const std::size_t after = o.short_scans.steps_after + cut.uniform_int(o.short_scans.jitter_steps + 1);
    const std::size_t lo = center >= before ? center - before : 0;
    const std::size_t hi = std::min(steps.size(), center + after + 1);
    add_scan(steps, lo, hi, "short", target);
  }

  // Render every frame (B-mode, trilinear).
  std::vector<Eigen::Isometry3d> poses;
  poses.reserve(out.frames.size());
  for (const auto& r : out.frames) poses.push_back(sim::probe_pose(to_vec(r.position_mm), r.rotation_deg));
  out.images.resize(out.frames.size() * out.frame_bytes());
  const sim::Slicer slicer(subject.image, probe);
  const auto results = slicer.render_batch(poses, out.images.data(), 1);
  for (std::size_t i = 0; i < results.size(); ++i) out.frames[i].coverage = static_cast<float>(results[i].coverage);
  // The lumen's shape in each frame's label slice.
  const int lumen = subject.label_id("lumen");
  std::vector<std::uint8_t> label_slice(out.frame_bytes());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    sim::Slicer::render_labels(subject.labels, probe, poses[i], label_slice.data());
    const LumenShape shape = lumen_shape(label_slice.data(), probe, lumen);
    FrameRecord& r = out.frames[i];
    r.lumen_components = shape.components;
    r.lumen_elongation = shape.elongation;
    r.lumen_gap_mm = shape.gap_mm;
    r.lumen_area_mm2 = shape.area_mm2;
  }
  out.check_consistent();
  return out;
}

}  // namespace ragruss::demo
