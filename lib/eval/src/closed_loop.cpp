// The examination loop on one subject and its metrics.
#include "ragruss/eval/closed_loop.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/demo/expert.h"
#include "ragruss/sim/probe.h"
#include "ragruss/sim/slicer.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::eval {

using config::between;
using config::positive;

template <class V>
void LoopOptions::fields(V& v) {
  v("window_frames", window_frames, between(0, 1000));
  v("max_steps", max_steps, between(1, 100000));
  v("min_coverage", min_coverage, config::Range{0.0, 1.0, true, false});
  v("track_step_mm", track_step_mm, positive());
}

int resolved_window_frames(const LoopOptions& loop, int policy_window_frames) {
  RAGRUSS_CHECK(loop.window_frames != 1, "loop.window_frames: 1 is not a window (0 = the policies', or 2 to 1000)");
  if (loop.window_frames > 0) return loop.window_frames;
  return policy_window_frames > 0 ? policy_window_frames : kBuiltinWindowFrames;
}

template <class V>
void MetricOptions::fields(V& v) {
  v("duration_stages", duration_stages);
  v("recognition_stages", recognition_stages);
  v("final_view_stage", final_view_stage);
  v("min_lumen_share", min_lumen_share, config::unit_interval());
}

template <class V>
void EvaluateOptions::fields(V& v) {
  v("workflow", workflow);
  v("probe", probe);
  v("loop", loop);
  v("metrics", metrics);
  v("reference", reference);
  v("plot_width_px", plot_width_px, between(200, 8000));
  v("plot_height_px", plot_height_px, between(150, 8000));
  v("thumbnail_px", thumbnail_px, between(0, 512));
}

template void EvaluateOptions::fields<config::detail::Reader>(config::detail::Reader&);
template void EvaluateOptions::fields<config::detail::Writer>(config::detail::Writer&);

std::vector<std::string> metric_columns(const MetricOptions& m) {
  std::vector<std::string> c = m.duration_stages;
  c.insert(c.end(), m.recognition_stages.begin(), m.recognition_stages.end());
  c.push_back(m.final_view_stage);
  return c;
}

namespace {

// Extent of the volume along the scan axis (its 8 corners projected), mm.
std::pair<double, double> scan_extent(const volume::Geometry& g, const demo::StageRegions& regions) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d index((c & 1) ? g.size[0] - 1 : 0, (c & 2) ? g.size[1] - 1 : 0, (c & 4) ? g.size[2] - 1 : 0);
    const double a = regions.position_mm(g.index_to_world(index));
    lo = std::min(lo, a);
    hi = std::max(hi, a);
  }
  return {lo, hi};
}

double lumen_share(const std::vector<std::uint8_t>& labels, int lumen) {
  if (labels.empty()) return 0.0;
  const auto n = std::count(labels.begin(), labels.end(), static_cast<std::uint8_t>(lumen));
  return static_cast<double>(n) / static_cast<double>(labels.size());
}

}  // namespace

LoopResult run_closed_loop(const volume::Subject& subject, const workflow::Workflow& wf, const EvaluateOptions& options,
                           const Policy& policy) {
  const std::string who = "subject " + subject.annotation.subject;
  RAGRUSS_CHECK(static_cast<bool>(policy), who << ": no policy");
  const demo::StageRegions regions = demo::StageRegions::from_annotation(subject.annotation, wf);
  const sim::ProbeOptions& probe = options.probe;
  sim::check_probe_options(probe);
  const LoopOptions& lo = options.loop;
  const auto [extent_lo, extent_hi] = scan_extent(subject.labels.geometry, regions);
  const demo::LumenTrack track(subject, regions, probe, extent_lo, extent_hi, lo.track_step_mm);
  const sim::Slicer slicer(subject.image, probe);
  const int lumen = subject.label_id("lumen");
  const int gap = resolved_window_frames(lo, 0) - 1;
  const std::size_t frame_bytes = static_cast<std::size_t>(probe.rows) * probe.columns;

  LoopResult result;
  result.subject = subject.annotation.subject;
  result.regions = regions;
  Eigen::Vector3d footprint = track.refined_waypoint(1);
  double along = regions.position_mm(footprint), rotation = 0.0;
  int phase = static_cast<int>(demo::MotionPhase::forward);
  Feedback feedback;  // previous stage and executed motion, as every deployed policy is fed
  std::vector<std::uint8_t> labels(frame_bytes);
  for (int t = 0;; ++t) {
    if (t >= lo.max_steps) {
      result.outcome = "step_limit";
      break;
    }
    const Eigen::Isometry3d pose = sim::probe_pose(footprint, rotation);
    std::vector<std::uint8_t> frame(frame_bytes);
    const double coverage = slicer.render(pose, frame.data()).coverage;
    if (coverage < lo.min_coverage) {
      result.outcome = "left_volume";
      break;
    }
    sim::Slicer::render_labels(subject.labels, probe, pose, labels.data());
    result.final_lumen_share = lumen_share(labels, lumen);
    result.frames.push_back(std::move(frame));

    StepRecord rec;
    rec.step = t;
    rec.position_mm = {footprint.x(), footprint.y(), footprint.z()};
    rec.along_mm = along;
    rec.rotation_deg = rotation;
    rec.phase = static_cast<demo::MotionPhase>(phase);
    rec.coverage = coverage;
    rec.truth = demo::stage_at(regions, {along, rotation, rec.phase});

    Observation obs;
    obs.current = result.frames.back().data();
    obs.previous = result.frames[static_cast<std::size_t>(std::max(0, t - gap))].data();
    obs.rows = probe.rows;
    obs.cols = probe.columns;
    feedback.fill(obs);
    obs.probe_to_world = pose;
    obs.rotation_deg = rotation;
    obs.subject = result.subject;
    const auto start = std::chrono::steady_clock::now();
    rec.decision = with_context(who + ": step " + std::to_string(t), [&] { return policy(obs); });
    rec.latency_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();

    const int last_api = feedback.previous_api;  // the last motion executed (holds do not change it)
    rec.executed_api = feedback.record(rec.decision, wf);
    rec.stage = wf.valid_stage(rec.decision.stage) ? rec.decision.stage : 0;
    rec.invalid = rec.stage == 0 || !wf.valid_api(rec.decision.api);
    result.steps.push_back(rec);
    if (rec.executed_api < 0) continue;  // hold still

    const workflow::ApiSpec& api = wf.apis()[rec.executed_api];
    if (api.motion == "stop") {
      result.outcome = "stop";
      break;
    }
    if (api.motion == "translate") {
      along += api.direction * (rec.executed_api == last_api ? api.step_mm : api.first_step_mm);
      footprint = track.center_at(along);
    } else if (api.motion == "rotate") {
      rotation = std::min(api.max_deg, rotation + api.step_deg);
    }
    phase = phase_after_motion(phase, wf, rec.executed_api);
  }
  return result;
}

namespace {

// Nearest-rank percentile of a sorted list.
double percentile(const std::vector<double>& sorted, double p) {
  if (sorted.empty()) return 0.0;
  const std::size_t rank = static_cast<std::size_t>(std::ceil(p / 100.0 * sorted.size()));
  return sorted[std::min(sorted.size() - 1, rank == 0 ? 0 : rank - 1)];
}

}  // namespace

nlohmann::json score(const LoopResult& r, const workflow::Workflow& wf, const MetricOptions& m) {
  nlohmann::json per_stage = nlohmann::json::object(), details = nlohmann::json::object();
  double sum = 0.0;
  int columns = 0;
  auto stage_of = [&](const std::string& name, const char* key) {
    const int s = wf.find_stage(name);
    RAGRUSS_CHECK(s > 0, "metrics." << key << ": unknown stage \"" << name << "\" (known: " << wf.stage_list() << ")");
    return s;
  };
  for (const auto& name : m.duration_stages) {
    const int s = stage_of(name, "duration_stages");
    int annotated = 0, recognized = 0, first_annotated = -1, first_predicted = -1;
    for (const auto& st : r.steps) {
      if (st.truth == s) {
        ++annotated;
        recognized += st.stage == s;
        if (first_annotated < 0) first_annotated = st.step;
      }
      if (st.stage == s && first_predicted < 0) first_predicted = st.step;
    }
    const double x = annotated ? static_cast<double>(recognized) / annotated : 0.0;
    per_stage[name] = x;
    details[name] = {{"annotated_steps", annotated}, {"recognised_steps", recognized}};
    // When the stage was entered against when it was first answered (negative: answered early).
    auto step_or_null = [](int step) { return step < 0 ? nlohmann::json(nullptr) : nlohmann::json(step); };
    details[name]["first_annotated_step"] = step_or_null(first_annotated);
    details[name]["first_predicted_step"] = step_or_null(first_predicted);
    details[name]["entry_offset_steps"] = first_annotated < 0 || first_predicted < 0
                                              ? nlohmann::json(nullptr)
                                              : nlohmann::json(first_predicted - first_annotated);
    sum += x;
    ++columns;
  }
  for (const auto& name : m.recognition_stages) {
    const int s = stage_of(name, "recognition_stages");
    nlohmann::json d = {{"first_predicted_step", nullptr}, {"truth_there", nullptr}, {"waypoint_margin_mm", nullptr}};
    double x = 0.0;
    for (const auto& st : r.steps)
      if (st.stage == s) {
        d["first_predicted_step"] = st.step;
        d["truth_there"] = st.truth;
        const auto& g = r.regions;
        if (s <= g.stage_count() && s <= static_cast<int>(g.stage_phase.size()) &&
            g.phase_direction[static_cast<int>(g.stage_phase[s - 1])] != 0)
          d["waypoint_margin_mm"] = g.past_start_mm(s, st.along_mm);
        x = st.truth == s ? 1.0 : 0.0;
        break;
      }
    int reached = 0;
    for (const auto& st : r.steps) reached += st.truth == s;
    d["truth_steps"] = reached;
    per_stage[name] = x;
    details[name] = d;
    sum += x;
    ++columns;
  }
  {
    const int s = stage_of(m.final_view_stage, "final_view_stage");
    const int last_truth = r.steps.empty() ? 0 : r.steps.back().truth;
    const bool pass = r.outcome == "stop" && last_truth == s && r.final_lumen_share >= m.min_lumen_share;
    per_stage[m.final_view_stage] = pass ? 1.0 : 0.0;
    details[m.final_view_stage] = {{"outcome", r.outcome},
                                   {"final_truth", last_truth},
                                   {"final_lumen_share", r.final_lumen_share},
                                   {"final_rotation_deg", r.steps.empty() ? 0.0 : r.steps.back().rotation_deg}};
    sum += pass ? 1.0 : 0.0;
    ++columns;
  }
  int invalid = 0, invalid_stage = 0, invalid_api = 0;
  std::vector<double> latencies;
  for (const auto& st : r.steps) {
    invalid += st.invalid;
    invalid_stage += st.stage == 0;
    invalid_api += !wf.valid_api(st.decision.api);
    latencies.push_back(st.latency_ms);
  }
  std::vector<double> sorted = latencies;
  std::sort(sorted.begin(), sorted.end());
  nlohmann::json out;
  out["per_stage"] = per_stage;
  out["average"] = sum / columns;
  out["details"] = details;
  out["steps"] = static_cast<int>(r.steps.size());
  out["invalid_answers"] = invalid;
  out["invalid_stages"] = invalid_stage;
  out["invalid_apis"] = invalid_api;
  out["outcome"] = r.outcome;
  out["latency_ms"] = {{"median", percentile(sorted, 50.0)}, {"p95", percentile(sorted, 95.0)}};
  out["latencies_ms"] = latencies;
  return out;
}

}  // namespace ragruss::eval
