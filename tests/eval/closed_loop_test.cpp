// The examination loop on fast phantom subjects with simple policies.
#include "ragruss/eval/closed_loop.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <memory>

#include "fixture.h"
#include "ragruss/demo/expert.h"
#include "ragruss/demo/stages.h"
#include "support/test_support.h"

namespace ragruss::eval {
namespace {

using test::carotid;

Policy builtin(const std::string& mode, const volume::Subject& s, const demo::StageRegions& regions,
               const EvaluateOptions& o) {
  PolicyContext ctx;
  ctx.workflow = &carotid();
  ctx.subject = &s;
  ctx.regions = &regions;
  ctx.probe = &o.probe;
  return builtin_policy_factory()(mode, ctx);
}

struct Case {
  explicit Case(const volume::Subject& s = test::subject(0))
      : subject(s), regions(demo::StageRegions::from_annotation(s.annotation, carotid())) {}
  const volume::Subject& subject;
  demo::StageRegions regions;
  EvaluateOptions options;
};

TEST(ClosedLoop, OracleScoresOneOnEveryMetric) {
  for (int i = 0; i < test::kSubjects; ++i) {
    Case run(test::subject(i));
    const LoopResult r =
        run_closed_loop(run.subject, carotid(), run.options, builtin("oracle", run.subject, run.regions, run.options));
    ASSERT_EQ(r.outcome, "stop") << i;
    const auto j = score(r, carotid(), run.options.metrics);
    for (const auto& c : metric_columns(run.options.metrics))
      EXPECT_DOUBLE_EQ(j["per_stage"][c].get<double>(), 1.0) << c;
    EXPECT_DOUBLE_EQ(j["average"].get<double>(), 1.0);
    EXPECT_EQ(j["invalid_answers"], 0);
    // Every stage is visited in workflow order; the motions are the workflow's.
    int last = 0;
    for (const auto& s : r.steps) {
      EXPECT_EQ(s.stage, s.truth);
      EXPECT_GE(s.truth, last);
      last = s.truth;
    }
    EXPECT_EQ(last, 8);
    std::vector<int> seen(9, 0);
    for (const auto& s : r.steps) seen[s.truth]++;
    for (int st = 1; st <= 8; ++st) EXPECT_GT(seen[st], 0) << "stage " << st;
    EXPECT_EQ(seen[7], 8);  // 10-degree steps 10..80 rotate, 90 is longitudinal
    // Starts at the first refined waypoint; forward 1 mm, return 2 mm then 1.5 mm.
    EXPECT_NEAR(r.steps[0].along_mm, run.regions.start_mm[0], 1e-9);
    EXPECT_NEAR(r.steps[1].along_mm - r.steps[0].along_mm, 1.0, 1e-9);
    std::size_t k = 0;
    while (r.steps[k].truth != 5) ++k;
    EXPECT_NEAR(r.steps[k - 1].along_mm - r.steps[k].along_mm, 2.0, 1e-9);
    if (r.steps[k + 1].truth == 5) {
      EXPECT_NEAR(r.steps[k].along_mm - r.steps[k + 1].along_mm, 1.5, 1e-9);
    }
    EXPECT_DOUBLE_EQ(r.steps.back().rotation_deg, 90.0);
    EXPECT_EQ(r.frames.size(), r.steps.size());
  }
}

// A policy that answers the given stages in turn, each with its stage's next API (stage 0: invalid).
Policy scripted_answers(const workflow::Workflow& wf, std::vector<int> answered) {
  auto call = std::make_shared<std::size_t>(0);
  return [&wf, answered = std::move(answered), call](const Observation&) {
    Decision d;
    d.stage = answered.at((*call)++);
    d.api = d.stage ? demo::next_api_index(wf, d.stage) : -1;
    return d;
  };
}

// "+confirm": a change of stage counts at its second consecutive answer; a single different answer
// reports the held stage and its next API; invalid answers pass through.
TEST(ClosedLoop, ConfirmHoldsAStageUntilTwoAnswersAgree) {
  const workflow::Workflow& wf = carotid();
  const std::vector<int> answered{1, 1, 2, 1, 2, 2, 3, 0, 3, 4};
  const std::vector<int> reported{1, 1, 1, 1, 1, 2, 2, 0, 3, 3};
  const Policy policy = confirm_stage_changes(scripted_answers(wf, answered), wf);
  for (std::size_t t = 0; t < answered.size(); ++t) {
    const Decision d = policy(Observation{});
    EXPECT_EQ(d.stage, reported[t]) << "step " << t;
    EXPECT_EQ(d.api, d.stage ? demo::next_api_index(wf, d.stage) : -1) << "step " << t;
    EXPECT_EQ(d.extra.contains("confirm"), answered[t] != 0 && answered[t] != reported[t]) << "step " << t;
  }
  // In the loop: the oracle confirmed reaches every stage one step late and still stops.
  Case run;
  const LoopResult r =
      run_closed_loop(run.subject, wf, run.options,
                      confirm_stage_changes(builtin("oracle", run.subject, run.regions, run.options), wf));
  ASSERT_EQ(r.outcome, "stop");
  int changes = 0;
  for (std::size_t t = 1; t < r.steps.size(); ++t)
    if (r.steps[t].stage != r.steps[t - 1].stage) {
      ++changes;
      EXPECT_TRUE(r.steps[t - 1].decision.extra.contains("confirm")) << "step " << t;
      EXPECT_EQ(r.steps[t].stage, r.steps[t - 1].truth) << "step " << t;
    }
  EXPECT_EQ(changes, wf.stage_count() - 1);
}

// "+confirm-motion": only a change to a stage with another next API waits for a second answer; in the
// carotid workflow 1 -> 2 -> 3 (tracking forward), 4 -> 5 (backward) and 6 -> 7 (rotation) are taken
// at once; 3 -> 4 (forward -> backward), 5 -> 6 (backward -> rotation) and 7 -> 8 (stop) are confirmed.
TEST(ClosedLoop, ConfirmMotionConfirmsOnlyAChangeOfMotion) {
  const workflow::Workflow& wf = carotid();
  const std::vector<int> answered{1, 2, 1, 3, 4, 3, 4, 4, 5, 6, 6, 7, 8, 8};
  const std::vector<int> reported{1, 2, 1, 3, 3, 3, 3, 4, 5, 5, 6, 7, 7, 8};
  const Policy policy = confirm_stage_changes(scripted_answers(wf, answered), wf, 2, true);
  std::vector<int> got;
  for (std::size_t t = 0; t < answered.size(); ++t) {
    const Decision d = policy(Observation{});
    EXPECT_EQ(d.api, demo::next_api_index(wf, d.stage)) << "step " << t;
    got.push_back(d.stage);
  }
  EXPECT_EQ(got, reported);
  // A same-motion answer is taken even back to an earlier stage (2 -> 1), as the plain loop would.
  // In the loop: the oracle reaches the same-motion stages on time and the others one step late.
  Case run;
  const LoopResult r =
      run_closed_loop(run.subject, wf, run.options,
                      confirm_stage_changes(builtin("oracle", run.subject, run.regions, run.options), wf, 2, true));
  ASSERT_EQ(r.outcome, "stop");
  for (std::size_t t = 1; t < r.steps.size(); ++t) {
    const int from = r.steps[t - 1].stage, to = r.steps[t].stage;
    if (from == to) continue;
    const bool same_motion = wf.stage(from).next_api == wf.stage(to).next_api;
    EXPECT_EQ(r.steps[t - 1].decision.extra.contains("confirm"), !same_motion) << "step " << t;
  }
}

// "+confirm3": a change of stage counts once two of the last three valid answers name it; answers
// before the held stage was taken do not count, nor do invalid ones.
TEST(ClosedLoop, ConfirmWithAWindowTakesTwoOfTheLastAnswers) {
  const workflow::Workflow& wf = carotid();
  const auto reported_by = [&](const std::vector<int>& answered, int window) {
    const Policy policy = confirm_stage_changes(scripted_answers(wf, answered), wf, window);
    std::vector<int> out;
    for (std::size_t t = 0; t < answered.size(); ++t) {
      const Decision d = policy(Observation{});
      EXPECT_EQ(d.api, d.stage ? demo::next_api_index(wf, d.stage) : -1) << "step " << t;
      out.push_back(d.stage);
    }
    return out;
  };
  const std::vector<int> answered{1, 2, 1, 2, 1, 1, 1, 2, 0, 1, 2, 3, 2, 3, 3};
  EXPECT_EQ(reported_by(answered, 3), (std::vector<int>{1, 1, 1, 2, 2, 1, 1, 1, 0, 1, 2, 2, 2, 3, 3}));
  // Window 2 is "+confirm": two answers in a row, as the filter's default.
  EXPECT_EQ(reported_by(answered, 2), (std::vector<int>{1, 1, 1, 1, 1, 1, 1, 1, 0, 1, 1, 1, 1, 1, 3}));
  // Window 4: the 2 three answers back still counts.
  EXPECT_EQ(reported_by({1, 2, 1, 1, 2, 1}, 4), (std::vector<int>{1, 1, 1, 1, 2, 2}));
  EXPECT_EQ(reported_by({1, 2, 1, 1, 2, 1}, 3), (std::vector<int>{1, 1, 1, 1, 1, 1}));
  for (int bad : {1, kMaxConfirmWindow + 1})
    EXPECT_NE(ragruss::test::error_of([&] {
                confirm_stage_changes([](const Observation&) { return Decision{}; }, wf, bad);
              }).find("+confirm: a window of " + std::to_string(bad)),
              std::string::npos);
}

// "+retract": on the step after a stage was entered with the same motion (carotid 2 and 3) from the
// stage before, the filter first asks with that stage as the previous stage, and goes back to it when
// that answer names it. The inner policy locks in as the plain loop does: it never answers below the
// previous stage it is given, and it answers bifurcation early once, at step 3.
TEST(ClosedLoop, RetractTakesBackAnEarlyAnswerOfTheSameMotion) {
  const workflow::Workflow& wf = carotid();
  EXPECT_TRUE(wf.same_motion_as_next(1));
  EXPECT_TRUE(wf.same_motion_as_next(2));
  for (int s : {0, 3, 4, 5, 6, 7, 8}) EXPECT_FALSE(wf.same_motion_as_next(s)) << s;
  const std::vector<int> truth{1, 1, 2, 2, 2, 2, 3, 3, 4, 4};
  std::vector<int> asked_with;  // the previous stage of every inner query
  const Policy lock_in = [&](const Observation& o) {
    asked_with.push_back(o.previous_stage);
    Decision d;
    d.stage = o.step == 3 ? 3 : std::max(truth.at(static_cast<std::size_t>(o.step)), o.previous_stage);
    d.api = demo::next_api_index(wf, d.stage);
    return d;
  };
  // The loop feeds each answer back as the next step's previous stage.
  const auto run = [&](const Policy& policy, std::vector<Decision>& decisions) {
    std::vector<int> stages;
    asked_with.clear();
    Observation o;
    for (int t = 0; t < static_cast<int>(truth.size()); ++t) {
      o.step = t;
      decisions.push_back(policy(o));
      EXPECT_EQ(decisions.back().api, demo::next_api_index(wf, decisions.back().stage)) << "step " << t;
      stages.push_back(decisions.back().stage);
      o.previous_stage = stages.back();
    }
    return stages;
  };
  std::vector<Decision> plain, retracting, wider;
  EXPECT_EQ(run(lock_in, plain), (std::vector<int>{1, 1, 2, 3, 3, 3, 3, 3, 4, 4}));  // locked in
  EXPECT_EQ(asked_with, (std::vector<int>{0, 1, 1, 2, 3, 3, 3, 3, 3, 4}));
  EXPECT_EQ(run(retract_same_motion(lock_in, wf), retracting), (std::vector<int>{1, 1, 2, 3, 2, 2, 3, 3, 4, 4}));
  // The first step in 2 and in 3 asks twice (the stage before first) unless that answer is taken;
  // the 2 reached by taking 3 back is not retracted to 1.
  EXPECT_EQ(asked_with, (std::vector<int>{0, 1, 1, 1, 2, 2, 2, 2, 2, 3, 3, 4}));
  EXPECT_EQ(retracting[3].extra["retract"]["answered_stage"], wf.stage(3).name);
  EXPECT_EQ(retracting[4].extra["retract"]["from_stage"], wf.stage(3).name);
  EXPECT_EQ(retracting[7].extra["retract"]["answered_stage"], wf.stage(3).name);
  for (int t : {0, 1, 2, 5, 6, 8, 9}) EXPECT_FALSE(retracting[t].extra.contains("retract")) << "step " << t;
  // "+retract2": the second step in a stage asks twice as well.
  EXPECT_EQ(run(retract_same_motion(lock_in, wf, 2), wider), (std::vector<int>{1, 1, 2, 3, 2, 2, 3, 3, 4, 4}));
  EXPECT_EQ(asked_with, (std::vector<int>{0, 1, 1, 1, 2, 2, 2, 2, 2, 3, 2, 3, 4}));
  for (int bad : {0, kMaxRetractWindow + 1})
    EXPECT_NE(ragruss::test::error_of([&] {
                retract_same_motion(lock_in, wf, bad);
              }).find("+retract: a window of " + std::to_string(bad)),
              std::string::npos);
  // The oracle does not depend on the previous stage: with +retract it still scores 1.0.
  Case c;
  const LoopResult r = run_closed_loop(c.subject, wf, c.options,
                                       retract_same_motion(builtin("oracle", c.subject, c.regions, c.options), wf));
  ASSERT_EQ(r.outcome, "stop");
  EXPECT_DOUBLE_EQ(score(r, wf, c.options.metrics)["average"].get<double>(), 1.0);
}

TEST(ClosedLoop, AlwaysWrongScoresWhatTheDefinitionsSay) {
  Case run;
  const Policy oracle = builtin("oracle", run.subject, run.regions, run.options);
  const Policy wrong = builtin("always-wrong", run.subject, run.regions, run.options);
  const LoopResult a = run_closed_loop(run.subject, carotid(), run.options, oracle);
  const LoopResult b = run_closed_loop(run.subject, carotid(), run.options, wrong);
  ASSERT_EQ(a.steps.size(), b.steps.size());  // the oracle's trajectory
  for (std::size_t i = 0; i < a.steps.size(); ++i) {
    EXPECT_EQ(a.steps[i].position_mm, b.steps[i].position_mm);
    EXPECT_NE(b.steps[i].stage, b.steps[i].truth);
  }
  const auto j = score(b, carotid(), run.options.metrics);
  for (const char* c : {"Examine CCA proximal", "Examine CCA distal", "Examine bifurcation",
                        "Transverse scan completed", "Return completed"})
    EXPECT_DOUBLE_EQ(j["per_stage"][c].get<double>(), 0.0) << c;
  EXPECT_DOUBLE_EQ(j["per_stage"]["Longitudinal scan completed"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(j["average"].get<double>(), 1.0 / 6.0);
}

TEST(ClosedLoop, InvalidDecisionsAreCountedAndRepeatTheLastMotionAndStage) {
  Case run;
  const Policy oracle = builtin("oracle", run.subject, run.regions, run.options);
  std::vector<int> previous_stages;
  const Policy flaky = [&](const Observation& obs) {
    previous_stages.push_back(obs.previous_stage);
    Decision d = oracle(obs);
    if (obs.step == 0 || obs.step % 3 == 2) d.api = -1;  // unparsable API
    if (obs.step == 4) d.stage = 0;                      // unparsable stage
    if (obs.step == 7) d.stage = 42;                     // out of range
    d.text = "garbled";
    return d;
  };
  const LoopResult r = run_closed_loop(run.subject, carotid(), run.options, flaky);
  ASSERT_GT(r.steps.size(), 10u);
  EXPECT_EQ(r.steps[0].executed_api, -1);  // nothing to repeat at the first step: hold still
  EXPECT_EQ(r.steps[1].position_mm, r.steps[0].position_mm);
  int expected_invalid = 0;
  for (const auto& s : r.steps) {
    const bool bad = s.step == 0 || s.step % 3 == 2 || s.step == 4 || s.step == 7;
    expected_invalid += bad;
    EXPECT_EQ(s.invalid, bad) << s.step;
    if (s.step > 0 && s.decision.api < 0) {
      EXPECT_EQ(s.executed_api, r.steps[s.step - 1].executed_api) << s.step;
    }
  }
  EXPECT_EQ(r.steps[4].stage, 0);
  EXPECT_EQ(r.steps[7].stage, 0);
  // An invalid stage leaves the last valid one as the next step's previous stage (not "no previous stage").
  ASSERT_GT(r.steps[3].stage, 0);
  EXPECT_EQ(previous_stages[5], r.steps[3].stage);
  EXPECT_EQ(previous_stages[8], r.steps[6].stage);
  EXPECT_EQ(previous_stages[6], r.steps[5].stage);
  const auto j = score(r, carotid(), run.options.metrics);
  EXPECT_EQ(j["invalid_answers"], expected_invalid);
  EXPECT_EQ(j["invalid_stages"], 2);
}

TEST(ClosedLoop, LeavingTheVolumeIsAFailure) {
  Case run;
  const int forward = carotid().api_index("tracking forward");
  const LoopResult r = run_closed_loop(run.subject, carotid(), run.options, [&](const Observation&) {
    Decision d;
    d.stage = 1;
    d.api = forward;
    return d;
  });
  EXPECT_EQ(r.outcome, "left_volume");
  ASSERT_FALSE(r.steps.empty());
  EXPECT_LT(static_cast<int>(r.steps.size()), run.options.loop.max_steps);
  for (const auto& s : r.steps) EXPECT_GE(s.coverage, run.options.loop.min_coverage);
  const auto j = score(r, carotid(), run.options.metrics);
  EXPECT_EQ(j["outcome"], "left_volume");
  EXPECT_DOUBLE_EQ(j["per_stage"]["Longitudinal scan completed"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(j["per_stage"]["Examine CCA proximal"].get<double>(), 1.0);  // it did say 1 while there
  EXPECT_DOUBLE_EQ(j["per_stage"]["Examine CCA distal"].get<double>(), 0.0);
}

TEST(ClosedLoop, StepLimitEndsTheRunAndRotationStopsAtMaxDeg) {
  Case run;
  run.options.loop.max_steps = 15;
  const int rotate = carotid().api_index("rotation clockwise");
  const LoopResult r = run_closed_loop(run.subject, carotid(), run.options, [&](const Observation&) {
    Decision d;
    d.stage = 8;
    d.api = rotate;
    return d;
  });
  EXPECT_EQ(r.outcome, "step_limit");
  ASSERT_EQ(r.steps.size(), 15u);
  EXPECT_DOUBLE_EQ(r.steps[0].rotation_deg, 0.0);
  EXPECT_EQ(r.steps[0].truth, 1);
  EXPECT_EQ(r.steps[1].truth, 7);  // rotating from the start: rotation phase
  EXPECT_DOUBLE_EQ(r.steps.back().rotation_deg, 90.0);
  EXPECT_EQ(r.steps.back().truth, 8);
  // Longitudinal view, but the examination never stopped: fails.
  EXPECT_DOUBLE_EQ(score(r, carotid(), run.options.metrics)["per_stage"]["Longitudinal scan completed"].get<double>(),
                   0.0);
}

TEST(ClosedLoop, PreviousFrameIsDStepsBack) {
  Case run;
  run.options.loop.max_steps = 12;
  const Policy oracle = builtin("oracle", run.subject, run.regions, run.options);
  std::vector<std::vector<std::uint8_t>> current, previous;
  const LoopResult r = run_closed_loop(run.subject, carotid(), run.options, [&](const Observation& obs) {
    const std::size_t n = static_cast<std::size_t>(obs.rows) * obs.cols;
    current.emplace_back(obs.current, obs.current + n);
    previous.emplace_back(obs.previous, obs.previous + n);
    return oracle(obs);
  });
  ASSERT_EQ(current.size(), 12u);
  const int gap = resolved_window_frames(run.options.loop, 0) - 1;
  EXPECT_EQ(gap, kBuiltinWindowFrames - 1);  // the built-in policies' window (loop.window_frames 0)
  for (int t = 0; t < 12; ++t) {
    EXPECT_EQ(previous[t], current[std::max(0, t - gap)]) << t;
    EXPECT_EQ(current[t], r.frames[t]) << t;
  }
  EXPECT_NE(current[5], current[1]);  // the probe moved
}

}  // namespace
}  // namespace ragruss::eval
