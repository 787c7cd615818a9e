#include "ragruss/eval/policy.h"

#include <algorithm>
#include <memory>
#include <vector>

#include "ragruss/core/error.h"
#include "ragruss/demo/stages.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::eval {

int phase_after_motion(int phase_index, const workflow::Workflow& wf, int api_index) {
  if (!wf.valid_api(api_index)) return phase_index;
  const workflow::ApiSpec& api = wf.apis()[api_index];
  int implied = phase_index;
  if (api.motion == "translate") {
    const int forward_direction = wf.next_api(1).direction;
    if (api.direction != forward_direction) implied = static_cast<int>(demo::MotionPhase::return_);
  } else if (api.motion == "rotate") {
    implied = static_cast<int>(demo::MotionPhase::rotation);
  }
  return std::max(phase_index, implied);
}

int Feedback::record(const Decision& d, const workflow::Workflow& wf) {
  if (wf.valid_stage(d.stage)) previous_stage = d.stage;
  if (wf.valid_api(d.api)) previous_api = d.api;
  ++step;
  return previous_api;
}

void Feedback::fill(Observation& o) const {
  o.previous_stage = previous_stage;
  o.previous_api = previous_api;
  o.step = step;
}

Policy confirm_stage_changes(Policy inner, const workflow::Workflow& wf, int window, bool motion_only) {
  RAGRUSS_CHECK(window >= 2 && window <= kMaxConfirmWindow,
                "+confirm: a window of " << window << " answers (2.." << kMaxConfirmWindow << ")");
  struct State {
    int held = 0;              // the stage the policy stands by (0: none yet)
    std::vector<int> earlier;  // the valid answers since the held stage was taken, the last window - 1
  };
  auto st = std::make_shared<State>();
  const workflow::Workflow* w = &wf;
  const std::size_t keep = static_cast<std::size_t>(window - 1);
  return [inner = std::move(inner), st, w, keep, motion_only](const Observation& o) {
    Decision d = inner(o);
    if (!w->valid_stage(d.stage)) return d;
    const bool named_before = std::find(st->earlier.begin(), st->earlier.end(), d.stage) != st->earlier.end();
    // With motion_only, a stage that moves the probe as the held one does needs no second answer.
    const bool same_motion = motion_only && st->held != 0 && w->stage(d.stage).next_api == w->stage(st->held).next_api;
    if (st->held == 0 || (d.stage != st->held && (named_before || same_motion))) {  // a new stage, taken
      st->held = d.stage;
      st->earlier.clear();
      return d;
    }
    st->earlier.push_back(d.stage);
    if (st->earlier.size() > keep) st->earlier.erase(st->earlier.begin());
    if (d.stage == st->held) return d;
    d.extra["confirm"] = {{"answered_stage", w->stage(d.stage).name}, {"held_stage", w->stage(st->held).name}};
    d.stage = st->held;
    d.api = demo::next_api_index(*w, st->held);
    return d;
  };
}

Policy retract_same_motion(Policy inner, const workflow::Workflow& wf, int window) {
  RAGRUSS_CHECK(window >= 1 && window <= kMaxRetractWindow,
                "+retract: a window of " << window << " steps (1.." << kMaxRetractWindow << ")");
  struct State {
    int stage = 0;  // the previous stage of the last observation
    int from = 0;   // the previous stage before that one
    int steps = 0;  // observations in a row with `stage` as their previous stage
  };
  auto st = std::make_shared<State>();
  const workflow::Workflow* w = &wf;
  return [inner = std::move(inner), st, w, window](const Observation& o) {
    const int s = o.previous_stage;
    if (s != st->stage) {
      st->from = st->stage;
      st->stage = s;
      st->steps = 0;
    }
    ++st->steps;
    // Only a stage just entered from the one before it (not one reached by taking an answer back).
    if (st->steps > window || st->from != s - 1 || !w->same_motion_as_next(s - 1)) return inner(o);
    Observation before = o;
    before.previous_stage = s - 1;
    Decision back = inner(before);
    if (back.stage == s - 1) {
      back.extra["retract"] = {{"from_stage", w->stage(s).name}};
      return back;
    }
    Decision d = inner(o);
    d.extra["retract"] = {
        {"answered_stage", w->valid_stage(back.stage) ? w->stage(back.stage).name : std::string("?")}};
    return d;
  };
}

std::string answer_text(const workflow::Workflow& wf, int stage, int api) {
  std::string text =
      wf.valid_stage(stage) ? wf.stage(stage).name + "; " + wf.stage(stage).explanation : std::string("?");
  text += "; ";
  text += wf.valid_api(api) ? wf.apis()[api].name : std::string("?");
  return text;
}

namespace {

// The ground-truth stage of what the robot knows: pose and executed motions.
class Oracle {
 public:
  Oracle(const workflow::Workflow& wf, const demo::StageRegions& regions) : wf_(wf), regions_(regions) {}
  int stage(const Observation& obs) {
    phase_ = phase_after_motion(phase_, wf_, obs.previous_api);
    const Eigen::Vector3d p = obs.probe_to_world.translation();
    return demo::stage_at(regions_,
                          {regions_.position_mm(p), obs.rotation_deg, static_cast<demo::MotionPhase>(phase_)});
  }

 private:
  const workflow::Workflow& wf_;
  const demo::StageRegions& regions_;
  int phase_ = static_cast<int>(demo::MotionPhase::forward);
};

}  // namespace

const std::vector<std::string>& builtin_modes() {
  static const std::vector<std::string> modes = {"oracle", "always-wrong"};
  return modes;
}

bool is_builtin_mode(const std::string& mode) {
  const auto& m = builtin_modes();
  return std::find(m.begin(), m.end(), mode) != m.end();
}

PolicyFactory builtin_policy_factory() {
  return [](const std::string& mode, const PolicyContext& ctx) -> Policy {
    RAGRUSS_CHECK(is_builtin_mode(mode), "unknown policy mode \"" << mode << "\" (built in: oracle, always-wrong)");
    RAGRUSS_CHECK(ctx.workflow && ctx.regions, "policy " << mode << ": the context lacks the workflow or the regions");
    const workflow::Workflow& wf = *ctx.workflow;
    auto oracle = std::make_shared<Oracle>(wf, *ctx.regions);
    const bool wrong = mode == "always-wrong";
    return [oracle, &wf, wrong](const Observation& obs) {
      const int truth = oracle->stage(obs);
      Decision d;
      d.api = demo::next_api_index(wf, truth);
      d.stage = wrong ? truth % wf.stage_count() + 1 : truth;
      d.text = answer_text(wf, d.stage, d.api);
      return d;
    };
  };
}

}  // namespace ragruss::eval
