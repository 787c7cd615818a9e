#pragma once
// What the closed-loop examination asks at every step (DESIGN section 9), and the built-in policies.
//
// A policy sees what a robot sees: the current frame I_t, the frame D steps back I_{t-D}, the stage
// it predicted at the previous step, the probe pose (robot kinematics) and the motion it executed
// last. It answers a stage, an API and its raw text. Model policies (lib/vlm: RAG only, VLM only,
// RAG-RUSS@k) are built by a PolicyFactory the app supplies; this module knows only the built-in
// reference policies and links no torch.
#include <Eigen/Geometry>
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace ragruss::volume {
struct Subject;
}
namespace ragruss::workflow {
class Workflow;
}
namespace ragruss::sim {
struct ProbeOptions;
}
namespace ragruss::demo {
struct StageRegions;
}

namespace ragruss::eval {

struct Observation {
  const std::uint8_t* current = nullptr;   // I_t: (rows, cols) uint8 B-mode, row-major
  const std::uint8_t* previous = nullptr;  // I_{t-D} (the earliest frame while fewer than D exist; I_0 at step 0)
  int rows = 0, cols = 0;
  int previous_stage = 0;  // 1-based stage predicted at step t-1; 0 at the first step or when it was invalid
  int previous_api =
      -1;  // index into workflow.apis() of the motion executed after step t-1; -1 at the first step or after a hold
  int step = 0;                                                      // t, 0-based
  Eigen::Isometry3d probe_to_world = Eigen::Isometry3d::Identity();  // pose of I_t, world mm
  double rotation_deg = 0.0;  // probe rotation about its depth axis, 0 = transverse
  std::string subject;        // subject id
};

struct Decision {
  int stage = 0;     // 1-based predicted stage; 0 (or out of range) = invalid / unparsable
  int api = -1;      // index into workflow.apis(); -1 (or out of range) = invalid
  std::string text;  // raw answer text (logged)
  nlohmann::json extra = nlohmann::json::object();  // logged as is: retrieved contexts, timings {encode_ms, ...}
};

// Called once per step, in step order, from one thread per (mode, subject).
using Policy = std::function<Decision(const Observation&)>;

// What a factory may use to build the policy of one (mode, subject). `subject` and `regions`
// (its labels and annotation) are ground truth: only reference policies (oracle) may read them;
// a model policy must use the observations alone.
struct PolicyContext {
  const workflow::Workflow* workflow = nullptr;
  const volume::Subject* subject = nullptr;
  const demo::StageRegions* regions = nullptr;
  const sim::ProbeOptions* probe = nullptr;
  std::size_t subject_index = 0;  // in the sorted list of evaluated subjects
  std::uint64_t seed = 0;         // the run's seed (for stochastic policies: derive per subject)
};

// Builds the policy of `mode` for one subject. Called concurrently from the worker threads (one call
// per (mode, subject)): it must be thread-safe, and so must the policies it returns if they share
// state. Throws Error for a mode it does not know.
using PolicyFactory = std::function<Policy(const std::string& mode, const PolicyContext& context)>;

// The motion phase implied by the executed motions, the one rule the evaluator's ground truth and
// the oracle share: forward until the first translation against the forward direction (the first
// stage's next API), return from then while translating, rotation from the first rotation on
// (demo::stage_at turns it into the longitudinal stage at the rotate API's max_deg). Phases never
// go back (a forward step during the return stays in the return phase). `stop` keeps the phase.
// phase_index: static_cast<int>(demo::MotionPhase).
int phase_after_motion(int phase_index, const workflow::Workflow& wf, int api_index);

// What a step feeds back to the next observation (DESIGN section 9): the decided stage when it is
// valid, else the last valid one (ours: an unparsable answer does not reset the examination to "no
// previous stage", which the model reads as its first step; 0 only before any valid answer), and the
// motion executed after it: the decided API when it is valid, else the last executed one repeated
// (-1: none yet, the probe holds still). One rule for
// the closed loop (run_closed_loop) and a deployed examination (`ask --serve --policy`), so that a
// robot's policy sees what evaluate's saw.
struct Feedback {
  int previous_stage = 0;  // for the next observation
  int previous_api = -1;   // executed after the last step
  int step = 0;            // the next observation's step
  // Takes decision d of the current step and returns the API executed after it (-1: hold still).
  int record(const Decision& d, const workflow::Workflow& wf);
  // Sets o's previous_stage, previous_api and step.
  void fill(Observation& o) const;
};

// Built-in reference policies (the names run_evaluate accepts without a factory):
//  "oracle"        the stage rules (demo::stage_at) applied to the observed pose and the motion phase
//                  implied by the executed motions, and the workflow's next API of that stage. It
//                  must score 1.0 on every metric; anything less points at the subject's annotation.
//  "always-wrong"  the oracle's motion, with a stage that is never the ground truth (the truth's
//                  successor, cyclically) and its answer text: the trajectory is the oracle's, every
//                  recognition fails. By the metric definitions it scores 0 on the duration stages,
//                  Transverse and Return completed, and 1 on Longitudinal completed (the final view
//                  is longitudinal): average 1/6.
const std::vector<std::string>& builtin_modes();
bool is_builtin_mode(const std::string& mode);
// The factory of the built-in policies (throws Error for other modes, naming the known ones).
PolicyFactory builtin_policy_factory();

// The "+confirm" filter (ours) around any policy of one (mode, subject): it keeps the stage it holds
// until another stage is named by two of the last `window` valid answers (the current one and one of
// the window - 1 before it; window 2: two consecutive answers, the mode suffix "+confirm"; window N:
// "+confirmN"). Answers before the held stage was taken do not count. An answer that is not taken is
// logged in extra.confirm ({answered_stage, held_stage}), but the step reports the held stage and
// executes that stage's next API, so the next observation's previous stage is still the held one.
// Invalid answers pass through unchanged (counted as invalid), leave the held stage as it is and do
// not count in the window. Against a single early answer, which the plain loop feeds back as the
// previous stage and rarely takes back. `wf` must outlive the returned policy; window in
// 2..kMaxConfirmWindow. motion_only ("+confirm-motion", "+confirmN-motion"): only a change to a stage
// whose next API differs from the held stage's waits for confirmation (the one that turns, rotates or
// stops the probe and cannot be taken back); a stage that moves the probe as the held one does is
// taken at its first answer.
constexpr int kMaxConfirmWindow = 8;
Policy confirm_stage_changes(Policy inner, const workflow::Workflow& wf, int window = 2, bool motion_only = false);

// The "+retract" filter (ours) around a policy of one (mode, subject), inside any +confirm: on the
// first `window` steps after the previous stage became s from s - 1, where s moves the probe as s - 1
// does (wf.same_motion_as_next(s - 1); carotid: stages 2 and 3), each step first asks `inner` with
// s - 1 as the previous stage, as if s had not been answered. If that answer names s - 1, the step
// takes it (the answer s is taken back; the probe moved as s - 1 moves, so nothing needs undoing) and
// logs extra.retract ({from_stage}). Otherwise it asks again with the true previous stage s and returns
// that answer, logging the first in extra.retract ({answered_stage}). A stage reached by taking an
// answer back is not retracted further. Against an early answer that locks in: fed back as the
// previous stage, it makes the retriever return contexts of the later stage, and no training sample
// answers the earlier stage against them. Costs a second query on those steps. The window stays
// short because later in s the second query is out of what training showed (a previous stage two
// stages behind) and answers the earlier stage where the probe has already passed it.
// "+retract" is window 1, "+retractN" window N (1..kMaxRetractWindow). `wf` must outlive the policy.
constexpr int kMaxRetractWindow = 8;
Policy retract_same_motion(Policy inner, const workflow::Workflow& wf, int window = 1);

// The text a reference policy answers for (stage, api): "<stage>; <explanation>; <api>".
std::string answer_text(const workflow::Workflow& wf, int stage, int api);

}  // namespace ragruss::eval
