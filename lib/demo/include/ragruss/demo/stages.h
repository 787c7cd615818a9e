#pragma once
// The stage rules of DESIGN section 5, as one reusable function: which workflow stage a probe state
// is in, from the annotation's waypoints, the probe position along the scan, its rotation and the
// motion phase. The expert demonstrations label every frame with it, and the closed-loop evaluator
// uses it for ground truth, so both agree by construction.
//
// The rules are read from the workflow table, not hard-coded per stage:
//  - every stage has a phase (forward | return | rotation | longitudinal, workflow `phase`);
//  - in a translating phase (forward, return) the stages follow each other along the motion
//    direction of the phase (the `direction` of the first stage's next API: +1 forward, -1 return);
//    stage s begins where its waypoint lies along the scan, the phase's first stage holds before
//    the second stage's waypoint. Carotid: forward 1 until the thyroid leaves the view (waypoint 2),
//    2 until the bulb starts (waypoint 3), 3 until the lumen is split (waypoint 4), 4 beyond; return
//    5 while ICA and ECA are separate, 6 once the probe is back at the converged bulb (waypoint 6);
//  - rotation: the rotation phase's stage while the rotation is below the longitudinal angle (the
//    rotate API's max_deg), then the longitudinal phase's stage; longitudinal: its stage.
#include <Eigen/Core>
#include <string>
#include <vector>

namespace ragruss::volume {
struct Annotation;
}
namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::demo {

enum class MotionPhase : int { forward = 0, return_ = 1, rotation = 2, longitudinal = 3 };
inline constexpr int kMotionPhaseCount = 4;
// "forward", "return", "rotation", "longitudinal" (the workflow's phase names).
const char* phase_name(MotionPhase phase);
// Inverse of phase_name; throws Error for other names.
MotionPhase parse_phase(const std::string& name);

// Where each stage begins, per subject (built from its annotation).
struct StageRegions {
  // Position along the scan = dot(scan_axis, p_world), mm. The probe's elevation axis in the
  // transverse view (world z, cranial, in the phantom frame).
  Eigen::Vector3d scan_axis{0.0, 0.0, 1.0};
  std::vector<MotionPhase> stage_phase;                    // per stage (index = stage number - 1)
  std::vector<double> start_mm;                            // per stage: position of its waypoint along the scan, mm
  int phase_direction[kMotionPhaseCount] = {1, -1, 0, 0};  // +1/-1: positions grow/shrink as the phase advances
  double longitudinal_deg = 90.0;                          // rotation (degrees) at which the view is longitudinal

  int stage_count() const { return static_cast<int>(start_mm.size()); }
  // First stage (1-based) of a phase, 0 when the workflow has none.
  int first_stage(MotionPhase phase) const;
  double position_mm(const Eigen::Vector3d& p_world) const { return scan_axis.dot(p_world); }
  // How far a position along the scan lies past stage s's start, along the motion of its phase
  // (negative: short of it); 0 for a stage of a phase that does not translate. s in 1..stage_count().
  double past_start_mm(int s, double position_mm) const {
    return phase_direction[static_cast<int>(stage_phase[s - 1])] * (position_mm - start_mm[s - 1]);
  }

  // From an annotation whose waypoints are in workflow order (volume::load_subject /
  // read_annotation order them). Throws Error naming the subject when a phase's waypoints are not
  // in order along its motion direction, or when the workflow's phases are not grouped.
  static StageRegions from_annotation(const volume::Annotation& annotation, const workflow::Workflow& wf);
};

// Where the probe is and how it is moving.
struct ProbeState {
  double position_mm = 0.0;   // along the scan (StageRegions::position_mm of the footprint centre)
  double rotation_deg = 0.0;  // about the probe's depth axis, 0 = transverse
  MotionPhase phase = MotionPhase::forward;
};

// The stage (1-based workflow number) of a probe state. Throws Error when the workflow has no
// stage for the phase.
int stage_at(const StageRegions& regions, const ProbeState& state);

// The index into workflow.apis() of the stage's next API (the workflow table).
int next_api_index(const workflow::Workflow& wf, int stage_number);

}  // namespace ragruss::demo
