#include "ragruss/demo/stages.h"

#include <cmath>

#include "ragruss/core/error.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::demo {

namespace {
constexpr const char* kPhaseNames[kMotionPhaseCount] = {"forward", "return", "rotation", "longitudinal"};
// Rotation closer than this to the longitudinal angle counts as reached (floating steps of 10 deg).
constexpr double kAngleTolerance_deg = 1e-6;
}  // namespace

const char* phase_name(MotionPhase phase) { return kPhaseNames[static_cast<int>(phase)]; }

MotionPhase parse_phase(const std::string& name) {
  for (int i = 0; i < kMotionPhaseCount; ++i)
    if (name == kPhaseNames[i]) return static_cast<MotionPhase>(i);
  RAGRUSS_FAIL("unknown motion phase \"" << name << "\" (expected forward, return, rotation or longitudinal)");
}

int StageRegions::first_stage(MotionPhase phase) const {
  for (int s = 0; s < stage_count(); ++s)
    if (stage_phase[s] == phase) return s + 1;
  return 0;
}

StageRegions StageRegions::from_annotation(const volume::Annotation& annotation, const workflow::Workflow& wf) {
  const std::string who = "subject " + annotation.subject;
  RAGRUSS_CHECK(static_cast<int>(annotation.waypoints.size()) == wf.stage_count(),
                who << ": annotation has " << annotation.waypoints.size() << " waypoints, the workflow has "
                    << wf.stage_count() << " stages");
  StageRegions r;
  for (int s = 1; s <= wf.stage_count(); ++s) {
    const volume::Waypoint& w = annotation.waypoints[s - 1];
    RAGRUSS_CHECK(w.stage == wf.stage(s).name, who << ": waypoint " << s << " is for stage \"" << w.stage
                                                   << "\", expected \"" << wf.stage(s).name
                                                   << "\" (waypoints must be in workflow order)");
    r.stage_phase.push_back(parse_phase(wf.stage(s).phase));
    r.start_mm.push_back(r.position_mm(Eigen::Vector3d(w.position_mm[0], w.position_mm[1], w.position_mm[2])));
  }
  // Phases must be contiguous runs in workflow order (forward, then return, ...).
  for (int s = 1; s < r.stage_count(); ++s)
    RAGRUSS_CHECK(static_cast<int>(r.stage_phase[s]) >= static_cast<int>(r.stage_phase[s - 1]),
                  "workflow " << wf.spec().name << ": stage " << s + 1 << " (phase " << phase_name(r.stage_phase[s])
                              << ") follows a stage of phase " << phase_name(r.stage_phase[s - 1])
                              << "; stages must be ordered forward, return, rotation, longitudinal");
  for (int p = 0; p < kMotionPhaseCount; ++p) {
    const MotionPhase phase = static_cast<MotionPhase>(p);
    const int first = r.first_stage(phase);
    if (!first) continue;
    const workflow::ApiSpec& api = wf.next_api(first);
    if (phase == MotionPhase::forward || phase == MotionPhase::return_) {
      RAGRUSS_CHECK(api.motion == "translate", "workflow " << wf.spec().name << ": stage " << first << " begins the "
                                                           << phase_name(phase) << " phase but its next API \""
                                                           << api.name << "\" does not translate");
      r.phase_direction[p] = api.direction;
      // Stage boundaries must advance along the phase's motion direction.
      for (int s = first + 1; s <= r.stage_count() && r.stage_phase[s - 1] == phase; ++s) {
        const double advance = api.direction * (r.start_mm[s - 1] - r.start_mm[s - 2]);
        RAGRUSS_CHECK(advance >= 0.0, who << ": the waypoint of stage " << s << " \"" << wf.stage(s).name << "\" ("
                                          << r.start_mm[s - 1]
                                          << " mm along the scan) lies before the waypoint of stage " << s - 1 << " ("
                                          << r.start_mm[s - 2] << " mm) in the " << phase_name(phase) << " direction");
      }
    } else if (phase == MotionPhase::rotation) {
      RAGRUSS_CHECK(api.motion == "rotate", "workflow " << wf.spec().name << ": stage " << first
                                                        << " begins the rotation phase but its next API \"" << api.name
                                                        << "\" does not rotate");
      r.longitudinal_deg = api.max_deg;
    }
  }
  return r;
}

int stage_at(const StageRegions& regions, const ProbeState& state) {
  MotionPhase phase = state.phase;
  if (phase == MotionPhase::rotation && state.rotation_deg >= regions.longitudinal_deg - kAngleTolerance_deg &&
      regions.first_stage(MotionPhase::longitudinal))
    phase = MotionPhase::longitudinal;
  const int first = regions.first_stage(phase);
  RAGRUSS_CHECK(first > 0, "the workflow has no stage for motion phase " << phase_name(phase));
  const int dir = regions.phase_direction[static_cast<int>(phase)];
  if (dir == 0) return first;
  int stage = first;
  for (int s = first + 1; s <= regions.stage_count() && regions.stage_phase[s - 1] == phase; ++s)
    if (regions.past_start_mm(s, state.position_mm) >= 0.0) stage = s;
  return stage;
}

int next_api_index(const workflow::Workflow& wf, int stage_number) {
  const int i = wf.api_index(wf.stage(stage_number).next_api);
  RAGRUSS_ASSERT(i >= 0);  // the workflow validates next_api names
  return i;
}

}  // namespace ragruss::demo
