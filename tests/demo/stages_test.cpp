#include "ragruss/demo/stages.h"

#include <gtest/gtest.h>

#include "ragruss/core/error.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"
#include "support/test_support.h"

namespace ragruss::demo {
namespace {

// Carotid waypoints along z: thyroid leaves the view at 30, bulb at 50, split at 60, converged at 55.
volume::Annotation carotid_annotation(const workflow::Workflow& wf) {
  const double z[8] = {10, 30, 50, 60, 60, 55, 55, 55};
  const double rot[8] = {0, 0, 0, 0, 0, 0, 0, 90};
  volume::Annotation a;
  a.subject = "synthetic";
  a.labels = {{"lumen", 1}, {"thyroid", 5}};
  for (int s = 1; s <= 8; ++s) a.waypoints.push_back({wf.stage(s).name, {1.0, 0.0, z[s - 1]}, rot[s - 1]});
  return a;
}

TEST(StageRules, ForwardReturnRotationLongitudinal) {
  const auto wf = workflow::Workflow::load(test::source_dir() / "configs/workflow/carotid.yaml");
  const StageRegions r = StageRegions::from_annotation(carotid_annotation(wf), wf);
  using P = MotionPhase;
  EXPECT_EQ(stage_at(r, {10.0, 0, P::forward}), 1);
  EXPECT_EQ(stage_at(r, {29.9, 0, P::forward}), 1);
  EXPECT_EQ(stage_at(r, {30.0, 0, P::forward}), 2);
  EXPECT_EQ(stage_at(r, {49.0, 0, P::forward}), 2);
  EXPECT_EQ(stage_at(r, {50.5, 0, P::forward}), 3);
  EXPECT_EQ(stage_at(r, {60.0, 0, P::forward}), 4);
  EXPECT_EQ(stage_at(r, {64.0, 0, P::forward}), 4);
  EXPECT_EQ(stage_at(r, {0.0, 0, P::forward}), 1);  // before the scan start: still the first stage
  // Return: separate lumens until back at the converged bulb.
  EXPECT_EQ(stage_at(r, {62.0, 0, P::return_}), 5);
  EXPECT_EQ(stage_at(r, {55.1, 0, P::return_}), 5);
  EXPECT_EQ(stage_at(r, {55.0, 0, P::return_}), 6);
  EXPECT_EQ(stage_at(r, {40.0, 0, P::return_}), 6);
  // The same position means different stages in different phases.
  EXPECT_EQ(stage_at(r, {57.0, 0, P::forward}), 3);
  EXPECT_EQ(stage_at(r, {57.0, 0, P::return_}), 5);
  EXPECT_EQ(stage_at(r, {55.0, 10, P::rotation}), 7);
  EXPECT_EQ(stage_at(r, {55.0, 80, P::rotation}), 7);
  EXPECT_EQ(stage_at(r, {55.0, 90, P::rotation}), 8);
  EXPECT_EQ(stage_at(r, {55.0, 90, P::longitudinal}), 8);
  EXPECT_DOUBLE_EQ(r.longitudinal_deg, 90.0);
  EXPECT_EQ(r.phase_direction[0], 1);
  EXPECT_EQ(r.phase_direction[1], -1);
}

TEST(StageRules, NextApiFollowsTheWorkflowTable) {
  const auto wf = workflow::Workflow::load_default();
  for (int s = 1; s <= wf.stage_count(); ++s)
    EXPECT_EQ(wf.apis()[next_api_index(wf, s)].name, wf.stage(s).next_api) << "stage " << s;
}

TEST(StageRules, OutOfOrderWaypointsAreAClearError) {
  const auto wf = workflow::Workflow::load_default();
  auto a = carotid_annotation(wf);
  a.waypoints[2].position_mm[2] = 20.0;  // bulb before the thyroid leaves the view
  try {
    StageRegions::from_annotation(a, wf);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("subject synthetic: the waypoint of stage 3"), std::string::npos) << e.what();
  }
  auto b = carotid_annotation(wf);
  b.waypoints[5].position_mm[2] = 70.0;  // converged beyond the split: the return never gets there
  EXPECT_THROW(StageRegions::from_annotation(b, wf), Error);
  auto c = carotid_annotation(wf);
  c.waypoints.pop_back();
  EXPECT_THROW(StageRegions::from_annotation(c, wf), Error);
}

TEST(StageRules, PhaseNames) {
  for (int p = 0; p < kMotionPhaseCount; ++p)
    EXPECT_EQ(parse_phase(phase_name(static_cast<MotionPhase>(p))), static_cast<MotionPhase>(p));
  EXPECT_THROW(parse_phase("sideways"), Error);
}

}  // namespace
}  // namespace ragruss::demo
