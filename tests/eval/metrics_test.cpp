// The metric definitions on hand-built step sequences (no simulator).
#include <gtest/gtest.h>

#include "ragruss/core/error.h"
#include "ragruss/eval/closed_loop.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::eval {
namespace {

const workflow::Workflow& wf() {
  static const workflow::Workflow w = workflow::Workflow::load_default();
  return w;
}

// Steps from (truth, predicted) pairs; the run ends by `outcome` with the given final lumen share.
LoopResult make(const std::vector<std::pair<int, int>>& steps, const std::string& outcome = "stop",
                double share = 0.1) {
  LoopResult r;
  r.subject = "s";
  r.outcome = outcome;
  r.final_lumen_share = share;
  for (std::size_t i = 0; i < steps.size(); ++i) {
    StepRecord s;
    s.step = static_cast<int>(i);
    s.truth = steps[i].first;
    s.stage = steps[i].second;
    s.decision.stage = steps[i].second;
    s.decision.api = 0;
    s.latency_ms = static_cast<double>(i + 1);
    r.steps.push_back(s);
  }
  return r;
}

double col(const nlohmann::json& j, const char* name) { return j["per_stage"][name].get<double>(); }

TEST(Metrics, DurationIsRecognizedOverAnnotatedSteps) {
  // Stage 1: 4 annotated, 3 recognised; stage 2: 2 annotated, 1 recognised; stage 3 never reached.
  const auto r = make({{1, 1}, {1, 1}, {1, 2}, {1, 1}, {2, 2}, {2, 3}});
  const auto j = score(r, wf(), MetricOptions{});
  EXPECT_DOUBLE_EQ(col(j, "Examine CCA proximal"), 0.75);
  EXPECT_DOUBLE_EQ(col(j, "Examine CCA distal"), 0.5);
  EXPECT_DOUBLE_EQ(col(j, "Examine bifurcation"), 0.0);  // a stage the run never reached scores 0
  EXPECT_EQ(j["details"]["Examine bifurcation"]["annotated_steps"], 0);
  EXPECT_DOUBLE_EQ(j["average"].get<double>(), (0.75 + 0.5) / 6.0);
}

TEST(Metrics, EntryOffsetsCompareTheFirstAnswerWithTheFirstAnnotatedStep) {
  // Distal entered at step 2, answered at step 1 (one early); bifurcation entered at step 4, answered
  // at step 6 (two late); proximal answered from the start; a stage never answered has no offset.
  const auto r = make({{1, 1}, {1, 2}, {2, 2}, {2, 2}, {3, 2}, {3, 2}, {3, 3}});
  const auto d = score(r, wf(), MetricOptions{})["details"];
  EXPECT_EQ(d["Examine CCA proximal"]["entry_offset_steps"], 0);
  EXPECT_EQ(d["Examine CCA distal"]["first_annotated_step"], 2);
  EXPECT_EQ(d["Examine CCA distal"]["first_predicted_step"], 1);
  EXPECT_EQ(d["Examine CCA distal"]["entry_offset_steps"], -1);
  EXPECT_EQ(d["Examine bifurcation"]["entry_offset_steps"], 2);
  const auto never = score(make({{1, 1}, {2, 1}}), wf(), MetricOptions{})["details"];
  EXPECT_TRUE(never["Examine CCA distal"]["first_predicted_step"].is_null());
  EXPECT_TRUE(never["Examine CCA distal"]["entry_offset_steps"].is_null());
  EXPECT_TRUE(never["Examine bifurcation"]["first_annotated_step"].is_null());
}

TEST(Metrics, RecognitionStagesPassOnlyWhenTheFirstPredictionIsInsideTheRegion) {
  // Transverse completed predicted first at truth 4: pass; Return completed predicted first while
  // still in stage 5 (too early), later inside 6: fail.
  auto j = score(make({{3, 3}, {4, 4}, {5, 5}, {5, 6}, {6, 6}, {7, 7}, {8, 8}}), wf(), MetricOptions{});
  EXPECT_DOUBLE_EQ(col(j, "Transverse scan completed"), 1.0);
  EXPECT_DOUBLE_EQ(col(j, "Return completed"), 0.0);
  EXPECT_EQ(j["details"]["Return completed"]["first_predicted_step"], 3);
  EXPECT_EQ(j["details"]["Return completed"]["truth_there"], 5);
  // Predicted early (at truth 3): fail; never predicted although reached: fail.
  j = score(make({{3, 4}, {4, 4}, {5, 5}, {6, 5}}), wf(), MetricOptions{});
  EXPECT_DOUBLE_EQ(col(j, "Transverse scan completed"), 0.0);
  EXPECT_DOUBLE_EQ(col(j, "Return completed"), 0.0);
  EXPECT_EQ(j["details"]["Return completed"]["truth_steps"], 1);
}

TEST(Metrics, RecognitionDetailsSayHowFarPastTheWaypointTheFirstAnswerWas) {
  // Waypoints along the scan: stage 4 at 40 mm (forward, positions grow), stage 6 at 30 mm (return,
  // positions shrink). Transverse completed first answered at 40.5 (0.5 mm past it); Return completed
  // first answered at 30.4, 0.4 mm short of its waypoint (early), later at 29.0 inside.
  auto r = make({{3, 3}, {4, 4}, {5, 5}, {5, 6}, {6, 6}, {7, 7}, {8, 8}});
  const double along[] = {39.0, 40.5, 38.5, 30.4, 29.0, 29.0, 29.0};
  for (std::size_t i = 0; i < r.steps.size(); ++i) r.steps[i].along_mm = along[i];
  r.steps[5].rotation_deg = 40.0;
  r.steps[6].rotation_deg = 90.0;
  using demo::MotionPhase;
  r.regions.stage_phase = {MotionPhase::forward,  MotionPhase::forward,     MotionPhase::forward,
                           MotionPhase::forward,  MotionPhase::return_,     MotionPhase::return_,
                           MotionPhase::rotation, MotionPhase::longitudinal};
  r.regions.start_mm = {0.0, 10.0, 20.0, 40.0, 40.0, 30.0, 30.0, 30.0};
  const auto d = score(r, wf(), MetricOptions{})["details"];
  EXPECT_NEAR(d["Transverse scan completed"]["waypoint_margin_mm"].get<double>(), 0.5, 1e-12);
  EXPECT_NEAR(d["Return completed"]["waypoint_margin_mm"].get<double>(), -0.4, 1e-12);
  EXPECT_DOUBLE_EQ(d["Longitudinal scan completed"]["final_rotation_deg"].get<double>(), 90.0);
  // Never answered, or no regions known: null.
  auto never = make({{3, 3}, {4, 3}, {5, 5}});
  never.regions = r.regions;
  EXPECT_TRUE(
      score(never, wf(), MetricOptions{})["details"]["Transverse scan completed"]["waypoint_margin_mm"].is_null());
  EXPECT_TRUE(score(make({{4, 4}}), wf(), MetricOptions{})["details"]["Transverse scan completed"]["waypoint_margin_mm"]
                  .is_null());
}

TEST(Metrics, FinalViewNeedsStopLongitudinalAndVisibleLumen) {
  const std::vector<std::pair<int, int>> steps = {{6, 6}, {7, 7}, {8, 3}};
  EXPECT_DOUBLE_EQ(col(score(make(steps), wf(), MetricOptions{}), "Longitudinal scan completed"),
                   1.0);  // the view, not the answer
  EXPECT_DOUBLE_EQ(col(score(make(steps, "step_limit"), wf(), MetricOptions{}), "Longitudinal scan completed"), 0.0);
  EXPECT_DOUBLE_EQ(col(score(make(steps, "left_volume"), wf(), MetricOptions{}), "Longitudinal scan completed"), 0.0);
  EXPECT_DOUBLE_EQ(col(score(make(steps, "stop", 0.01), wf(), MetricOptions{}), "Longitudinal scan completed"), 0.0);
  EXPECT_DOUBLE_EQ(col(score(make({{6, 6}, {7, 8}}), wf(), MetricOptions{}), "Longitudinal scan completed"), 0.0);
}

TEST(Metrics, CountsInvalidAnswersAndLatencyPercentiles) {
  auto r = make({{1, 1}, {1, 0}, {1, 1}, {2, 2}});
  r.steps[1].invalid = true;
  r.steps[2].decision.api = -1;
  r.steps[2].invalid = true;
  const auto j = score(r, wf(), MetricOptions{});
  EXPECT_EQ(j["invalid_answers"], 2);
  EXPECT_EQ(j["invalid_stages"], 1);
  EXPECT_EQ(j["invalid_apis"], 1);
  EXPECT_EQ(j["steps"], 4);
  EXPECT_DOUBLE_EQ(j["latency_ms"]["median"].get<double>(), 2.0);  // nearest rank of 1, 2, 3, 4
  EXPECT_DOUBLE_EQ(j["latency_ms"]["p95"].get<double>(), 4.0);
}

TEST(Metrics, UnknownStageNamesAreErrors) {
  MetricOptions m;
  m.duration_stages = {"Examine CCA middle"};
  EXPECT_THROW(score(make({{1, 1}}), wf(), m), Error);
}

}  // namespace
}  // namespace ragruss::eval
