#include "ragruss/demo/expert.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"
#include "support/test_support.h"

namespace ragruss::demo {
namespace {

// A controlled subject: a CCA of radius 3 mm drifting laterally (x = 2 + 0.05 z), 15 mm deep,
// dividing into two lumens 4 mm either side from z = 52 on, on a 0.5 mm grid, z in [0, 80] mm.
// Waypoints: 1 at z 5, 2 at 25, 3 at 40, 4/5 at 55, 6/7/8 at 48 (8 at 90 degrees).
volume::Subject synthetic_subject(const workflow::Workflow& wf) {
  volume::Geometry g;
  g.size = {100, 70, 161};
  g.spacing_mm = Eigen::Vector3d(0.5, 0.5, 0.5);
  g.origin_mm = Eigen::Vector3d(-25.0, 0.0, 0.0);
  volume::Subject s;
  s.dir = "synthetic";
  s.labels = volume::VolumeU8(g, 0);
  s.image = volume::VolumeU8(g, 120);
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const Eigen::Vector3d p = g.index_to_world(Eigen::Vector3d(i, j, k));
        const double cx = 2.0 + 0.05 * p.z(), dy = p.y() - 15.0;
        bool lumen = false;
        if (p.z() < 52.0) {
          lumen = std::hypot(p.x() - cx, dy) < 3.0;
        } else {
          lumen = std::hypot(p.x() - cx - 4.0, dy) < 2.5 || std::hypot(p.x() - cx + 4.0, dy) < 2.5;
        }
        if (lumen) {
          s.labels.at(i, j, k) = 1;
          s.image.at(i, j, k) = 5;
        } else if (p.z() < 25.0 && p.x() < cx - 6.0 && p.x() > cx - 14.0 && dy > -4 && dy < 4) {
          s.labels.at(i, j, k) = 4;  // thyroid
          s.image.at(i, j, k) = 200;
        }
      }
  s.annotation.subject = "synthetic";
  s.annotation.labels = {{"lumen", 1}, {"thyroid", 4}};
  const double z[8] = {5, 25, 40, 55, 55, 48, 48, 48};
  for (int st = 1; st <= 8; ++st)
    s.annotation.waypoints.push_back({wf.stage(st).name, {0.0, 0.0, z[st - 1]}, st == 8 ? 90.0 : 0.0});
  return s;
}

struct Fixture {
  workflow::Workflow wf = workflow::Workflow::load_default();
  volume::Subject subject = synthetic_subject(wf);
  sim::ProbeOptions probe;
  StageRegions regions = StageRegions::from_annotation(subject.annotation, wf);
  ExpertOptions options;
};

TEST(Expert, WaypointsAreRefinedToTheLumenCentroid) {
  Fixture fx;
  const LumenTrack track(fx.subject, fx.regions, fx.probe, 0.0, 70.0, 0.25);
  const double pixel_mm = fx.probe.footprint_width_mm / fx.probe.columns;
  for (int s = 1; s <= 8; ++s) {
    const Eigen::Vector3d p = track.refined_waypoint(s);
    const double z = fx.regions.start_mm[s - 1];
    EXPECT_NEAR(p.x(), 2.0 + 0.05 * z, 0.5 + pixel_mm) << "stage " << s;  // centroid of one or both lumens
    EXPECT_DOUBLE_EQ(p.z(), z);
    EXPECT_NEAR(track.center_at(z).x(), 2.0 + 0.05 * z, 0.5 + pixel_mm);
  }
  // The track re-centres between waypoints (the drift is linear, so interpolation would too; check
  // far from any waypoint).
  EXPECT_NEAR(track.center_at(15.0).x(), 2.75, 0.5 + pixel_mm);
}

TEST(Expert, CompleteScanFollowsTheWorkflow) {
  Fixture fx;
  const LumenTrack track(fx.subject, fx.regions, fx.probe, -5.0, 70.0, 0.25);
  const auto steps = plan_complete_scan(track, fx.regions, fx.wf, fx.options, 42, 0, 0);
  ASSERT_GT(steps.size(), 60u);
  const double tol = 2 * fx.options.perturbation.along_mm + 1e-9;
  int last_stage = 0;
  std::size_t i = 0;
  // Forward: 1 mm steps from the first waypoint to beyond the stage-4 waypoint.
  EXPECT_NEAR(steps[0].position_mm.z(), 5.0, fx.options.start_jitter_mm + fx.options.perturbation.along_mm + 1e-9);
  for (; i < steps.size() && steps[i].phase == MotionPhase::forward; ++i) {
    if (i > 0) EXPECT_NEAR(steps[i].position_mm.z() - steps[i - 1].position_mm.z(), 1.0, tol);
    EXPECT_GE(steps[i].stage, last_stage);
    last_stage = steps[i].stage;
  }
  EXPECT_EQ(last_stage, 4);
  EXPECT_GE(steps[i - 1].position_mm.z(), 55.0 + fx.options.forward_beyond_mm - 1.0 - 0.3);
  // Return: 2 mm, then 1.5 mm, until the lumens have converged (stage 6 reached, then stop).
  const std::size_t return_start = i;
  for (; i < steps.size() && steps[i].phase == MotionPhase::return_; ++i) {
    const double d = steps[i - 1].position_mm.z() - steps[i].position_mm.z();
    EXPECT_NEAR(d, i == return_start ? 2.0 : 1.5, tol);
    EXPECT_EQ(steps[i].stage, steps[i].position_mm.z() <= 48.0 ? 6 : 5);
  }
  EXPECT_EQ(steps[i - 1].stage, 6);
  EXPECT_GT(steps[i - 2].position_mm.z(), 48.0);  // stops at the first converged frame
  // Rotation in 10-degree steps to 90 (stage 7, the last at 90 is 8), then longitudinal frames.
  for (int k = 1; k <= 9; ++k, ++i) {
    ASSERT_LT(i, steps.size());
    EXPECT_EQ(steps[i].phase, MotionPhase::rotation);
    EXPECT_DOUBLE_EQ(steps[i].rotation_deg, 10.0 * k);
    EXPECT_EQ(steps[i].stage, k < 9 ? 7 : 8);
  }
  for (int k = 0; k < fx.options.longitudinal_frames; ++k, ++i) {
    ASSERT_LT(i, steps.size());
    EXPECT_EQ(steps[i].phase, MotionPhase::longitudinal);
    EXPECT_EQ(steps[i].stage, 8);
  }
  EXPECT_EQ(i, steps.size());
  // Every label is the stage rule applied to the actual (perturbed) pose and the phase; the probe
  // stays within the lateral perturbation of the lumen centre.
  for (const auto& s : steps) {
    EXPECT_EQ(s.stage, stage_at(fx.regions, {s.position_mm.z(), s.rotation_deg, s.phase}));
    EXPECT_LE(std::abs(s.position_mm.x() - track.center_at(s.position_mm.z()).x()), 0.2 + 1e-9);
  }
}

TEST(Expert, PerturbationsAreSeededPerSubjectAndScan) {
  Fixture fx;
  const LumenTrack track(fx.subject, fx.regions, fx.probe, -5.0, 70.0, 0.25);
  const auto a = plan_complete_scan(track, fx.regions, fx.wf, fx.options, 42, 3, 1);
  const auto b = plan_complete_scan(track, fx.regions, fx.wf, fx.options, 42, 3, 1);
  const auto c = plan_complete_scan(track, fx.regions, fx.wf, fx.options, 42, 3, 2);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].position_mm, b[i].position_mm);
  EXPECT_NE(a[0].position_mm, c[0].position_mm);
  ExpertOptions still = fx.options;
  still.perturbation = {0.0, 0.0};
  still.start_jitter_mm = 0.0;
  const auto d = plan_complete_scan(track, fx.regions, fx.wf, still, 42, 3, 1);
  EXPECT_DOUBLE_EQ(d[1].position_mm.z() - d[0].position_mm.z(), fx.wf.api("tracking forward").step_mm);
}

// The probe's lateral error: its footprint centre against the lumen-centred track, mm.
double lateral_error_mm(const LumenTrack& track, const PlannedStep& s) {
  return s.position_mm.x() - track.center_at(s.position_mm.z()).x();
}

// What every expert trajectory must show, whatever the perturbation mode: forward through stages
// 1..4 in order, the return through 5 to its first stage-6 frame, rotation 7 and the longitudinal 8,
// each label the stage rule applied to the actual pose. With return_beyond_steps the return goes on
// past its first stage-6 frame: stage 6 has 1 + return_beyond_steps frames.
void expect_every_stage_in_order(const Fixture& fx, const std::vector<PlannedStep>& steps, const std::string& what,
                                 int return_beyond_steps = 0) {
  const MotionPhase phase_of_stage[9] = {MotionPhase::forward, MotionPhase::forward,  MotionPhase::forward,
                                         MotionPhase::forward, MotionPhase::forward,  MotionPhase::return_,
                                         MotionPhase::return_, MotionPhase::rotation, MotionPhase::longitudinal};
  int last_stage = 0;
  std::vector<int> seen(9, 0);
  for (std::size_t i = 0; i < steps.size(); ++i) {
    const PlannedStep& s = steps[i];
    EXPECT_EQ(s.stage, stage_at(fx.regions, {s.position_mm.z(), s.rotation_deg, s.phase})) << what << " step " << i;
    EXPECT_GE(s.stage, last_stage) << what << " step " << i;
    if (s.stage != 8) EXPECT_EQ(s.phase, phase_of_stage[s.stage]) << what << " step " << i;
    last_stage = s.stage;
    ++seen[s.stage];
  }
  for (int st = 1; st <= 8; ++st) EXPECT_GT(seen[st], 0) << what << ": stage " << st << " never reached";
  // The return stops at its first converged frame (or return_beyond_steps steps past it).
  EXPECT_EQ(seen[6], 1 + return_beyond_steps) << what;
}

TEST(Expert, AccumulatedPerturbationsAreARandomWalkOfTheMotionCommands) {
  Fixture fx;
  const LumenTrack track(fx.subject, fx.regions, fx.probe, -5.0, 70.0, 0.25);
  ExpertOptions acc = fx.options;
  acc.perturbation.mode = "accumulated";
  const auto per_pose = plan_complete_scan(track, fx.regions, fx.wf, fx.options, 42, 3, 1);
  const auto a = plan_complete_scan(track, fx.regions, fx.wf, acc, 42, 3, 1);
  const auto b = plan_complete_scan(track, fx.regions, fx.wf, acc, 42, 3, 1);
  // Deterministic for a seed.
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].position_mm, b[i].position_mm);
    EXPECT_EQ(a[i].stage, b[i].stage);
  }
  // The same draws: the first pose agrees, later ones carry the sum of the earlier draws.
  EXPECT_EQ(a[0].position_mm, per_pose[0].position_mm);
  int differ = 0;
  for (std::size_t i = 1; i < std::min(a.size(), per_pose.size()); ++i)
    differ += a[i].position_mm != per_pose[i].position_mm;
  EXPECT_GT(differ, 50);
  // Forward: each step is the command (1 mm) plus one draw, so consecutive poses are within along_mm
  // of the step, while the error against the nominal 1 mm grid wanders beyond a single draw.
  const double along = acc.perturbation.along_mm;
  double max_grid_error = 0.0, max_lateral = 0.0;
  for (std::size_t i = 1; i < a.size() && a[i].phase == MotionPhase::forward; ++i) {
    EXPECT_NEAR(a[i].position_mm.z() - a[i - 1].position_mm.z(), 1.0, along + 1e-9) << "step " << i;
    max_grid_error = std::max(max_grid_error, std::abs(a[i].position_mm.z() - a[0].position_mm.z() - double(i)));
  }
  for (const auto& s : a) max_lateral = std::max(max_lateral, std::abs(lateral_error_mm(track, s)));
  EXPECT_GT(max_grid_error, 2 * along);
  EXPECT_GT(max_lateral, acc.perturbation.lateral_mm);  // per_pose never leaves +-lateral_mm
  EXPECT_LE(max_lateral, acc.perturbation.max_lateral_mm + 1e-9);
  expect_every_stage_in_order(fx, a, "accumulated");
}

TEST(Expert, AccumulatedLateralErrorStaysWithinItsBound) {
  Fixture fx;
  const LumenTrack track(fx.subject, fx.regions, fx.probe, -10.0, 75.0, 0.25);
  ExpertOptions acc = fx.options;
  acc.perturbation.mode = "accumulated";
  acc.perturbation.max_lateral_mm = 0.3;
  double max_lateral = 0.0;
  for (std::uint64_t scan = 0; scan < 20; ++scan)
    for (const auto& s : plan_complete_scan(track, fx.regions, fx.wf, acc, 5, 0, scan)) {
      const double e = std::abs(lateral_error_mm(track, s));
      EXPECT_LE(e, 0.3 + 1e-9) << "scan " << scan;
      max_lateral = std::max(max_lateral, e);
    }
  EXPECT_GT(max_lateral, 0.29);  // the walk reaches the bound: the clamp is what holds it
  // A zero bound: no lateral error at all.
  acc.perturbation.max_lateral_mm = 0.0;
  for (const auto& s : plan_complete_scan(track, fx.regions, fx.wf, acc, 5, 0, 0))
    EXPECT_NEAR(lateral_error_mm(track, s), 0.0, 1e-9);
}

TEST(Expert, EveryTrajectoryReachesEveryStageInBothModes) {
  Fixture fx;
  const LumenTrack track(fx.subject, fx.regions, fx.probe, -10.0, 75.0, 0.25);
  for (const std::string mode : {"per_pose", "accumulated"}) {
    ExpertOptions o = fx.options;
    o.perturbation.mode = mode;
    for (std::uint64_t scan = 0; scan < 40; ++scan) {
      const auto steps = plan_complete_scan(track, fx.regions, fx.wf, o, 11, 2, scan);
      expect_every_stage_in_order(fx, steps, mode + " scan " + std::to_string(scan));
      // The forward scan ends past the stage-4 waypoint plus forward_beyond_mm (less one step), on the
      // actual position in both modes.
      std::size_t i = 0;
      while (i + 1 < steps.size() && steps[i + 1].phase == MotionPhase::forward) ++i;
      EXPECT_GT(steps[i].position_mm.z(), 55.0 + o.forward_beyond_mm - 1.0 - o.perturbation.along_mm - 1e-9)
          << mode << " scan " << scan;
      EXPECT_LE(steps[i].position_mm.z(), 55.0 + o.forward_beyond_mm + o.perturbation.along_mm + 1e-9)
          << mode << " scan " << scan;
    }
  }
  // Short scans cut from accumulated trajectories still find their target stages (it throws if not).
  fx.options.perturbation.mode = "accumulated";
  fx.options.short_scans.count = 6;
  const SubjectFrames sf = make_subject_demos(fx.subject, fx.wf, fx.probe, fx.options, 7, 0);
  const auto counts = sf.stage_counts();
  for (int s = 0; s < 8; ++s) EXPECT_GT(counts[s], 0) << "stage " << s + 1;
}

TEST(Expert, ReturnBeyondStepsGoesOnPastTheConvergedBulbBeforeRotating) {
  Fixture fx;
  const LumenTrack track(fx.subject, fx.regions, fx.probe, -10.0, 75.0, 0.25);
  auto return_completed = [](const std::vector<PlannedStep>& steps) {
    std::vector<double> z;
    for (const auto& s : steps)
      if (s.phase == MotionPhase::return_ && s.stage == 6) z.push_back(s.position_mm.z());
    return z;
  };
  const auto plain = plan_complete_scan(track, fx.regions, fx.wf, fx.options, 11, 2, 0);
  ExpertOptions o = fx.options;
  o.return_beyond_steps = 2;
  const auto beyond = plan_complete_scan(track, fx.regions, fx.wf, o, 11, 2, 0);
  expect_every_stage_in_order(fx, beyond, "return_beyond_steps 2", 2);
  const auto z0 = return_completed(plain), z2 = return_completed(beyond);
  ASSERT_EQ(z0.size(), 1u);  // the paper's expert: the first frame at the waypoint, then the rotation
  ASSERT_EQ(z2.size(), 3u);
  EXPECT_LE(z2[0], 48.0);
  for (std::size_t i = 1; i < z2.size(); ++i)  // 1.5 mm further back each (+-0.3 mm perturbation either side)
    EXPECT_NEAR(z2[i - 1] - z2[i], 1.5, 0.6 + 1e-9);
  // The rotation starts where the return ended.
  std::size_t r = 0;
  while (beyond[r].phase != MotionPhase::rotation) ++r;
  EXPECT_EQ(beyond[r - 1].stage, 6);
  EXPECT_NEAR(beyond[r].position_mm.z(), z2.back(), 0.6 + 1e-9);
  EXPECT_EQ(beyond.size(), plain.size() + 2);
}

TEST(Expert, PerPoseIsTheDefaultAndUnknownModesAreErrors) {
  Fixture fx;
  const LumenTrack track(fx.subject, fx.regions, fx.probe, -5.0, 70.0, 0.25);
  EXPECT_EQ(fx.options.perturbation.mode, "per_pose");
  ExpertOptions named = fx.options;
  named.perturbation.mode = "per_pose";
  named.perturbation.max_lateral_mm = 0.05;  // not used by per_pose
  const auto a = plan_complete_scan(track, fx.regions, fx.wf, fx.options, 42, 0, 0);
  const auto b = plan_complete_scan(track, fx.regions, fx.wf, named, 42, 0, 0);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].position_mm, b[i].position_mm);

  const std::string from_config =
      test::error_of([] { config::load<DemosOptions>("", {"expert.perturbation.mode=sideways"}); });
  EXPECT_NE(from_config.find("expert.perturbation.mode"), std::string::npos) << from_config;
  EXPECT_NE(from_config.find("sideways"), std::string::npos) << from_config;
  EXPECT_NE(from_config.find("accumulated"), std::string::npos) << from_config;  // names the choices
  EXPECT_THROW(config::load<DemosOptions>("", {"expert.perturbation.max_lateral_mm=-1"}), Error);

  named.perturbation.mode = "sideways";
  const std::string from_api = test::error_of([&] { plan_complete_scan(track, fx.regions, fx.wf, named, 42, 0, 0); });
  EXPECT_NE(from_api.find("expert.perturbation.mode"), std::string::npos) << from_api;
}

TEST(Expert, SubjectDemosRenderEveryFrame) {
  Fixture fx;
  fx.options.short_scans.count = 6;
  const SubjectFrames sf = make_subject_demos(fx.subject, fx.wf, fx.probe, fx.options, 7, 0);
  ASSERT_EQ(sf.scans.size(), 9u);
  EXPECT_EQ(sf.images.size(), sf.frames.size() * 224 * 224);
  for (int s = 0; s < 3; ++s) EXPECT_EQ(sf.scans[s].kind, "complete");
  for (int j = 0; j < 6; ++j) {
    const ScanInfo& info = sf.scans[3 + j];
    EXPECT_EQ(info.kind, "short");
    const int target = fx.wf.stage_number(fx.options.short_scans.stages[j % 3]);
    EXPECT_EQ(info.target_stage, target);
    int hits = 0;
    for (int k = 0; k < info.frame_count; ++k) hits += sf.frames[info.first_frame + k].stage == target;
    EXPECT_GT(hits, 0);
    EXPECT_GE(info.frame_count, 5);
  }
  for (std::size_t i = 0; i < sf.frames.size(); ++i) {
    const FrameRecord& r = sf.frames[i];
    EXPECT_EQ(sf.api_names[r.next_api], fx.wf.stage(r.stage).next_api);
    EXPECT_EQ(r.probe_to_world[3], r.position_mm[0]);
    EXPECT_EQ(r.probe_to_world[11], r.position_mm[2]);
    // The lumen (dark) sits at the image centre column at 15 mm depth in transverse frames.
    if (r.rotation_deg == 0.0 && r.position_mm[2] < 50.0) {
      const std::uint8_t* img = sf.images.data() + i * sf.frame_bytes();
      EXPECT_LT(img[84 * 224 + 112], 60) << "frame " << i;
      EXPECT_GT(img[30 * 224 + 112], 60) << "frame " << i;
    }
  }
  const auto counts = sf.stage_counts();
  for (int s = 0; s < 8; ++s) EXPECT_GT(counts[s], 0) << "stage " << s + 1;
  // Every frame records the lumen of its label slice: one round lumen below z 50, two lumens with a
  // 3 mm wall gap (centres 8 mm apart, radius 2.5) above z 53 (the 0.5 mm voxels: a voxel's slack).
  ASSERT_TRUE(sf.has_lumen_shape());
  ASSERT_TRUE(sf.has_lumen_area());
  for (std::size_t i = 0; i < sf.frames.size(); ++i) {
    const FrameRecord& r = sf.frames[i];
    if (r.rotation_deg != 0.0) continue;
    if (r.position_mm[2] < 50.0) {
      EXPECT_EQ(r.lumen_components, 1) << "frame " << i;
      EXPECT_NEAR(r.lumen_area_mm2, M_PI * 9.0, 0.25 * M_PI * 9.0) << "frame " << i;  // radius 3 mm
      EXPECT_NEAR(r.lumen_elongation, 1.0, 0.15) << "frame " << i;  // a 3 mm disc of 0.5 mm voxels: up to 1.13
    } else if (r.position_mm[2] > 53.0) {
      EXPECT_EQ(r.lumen_components, 2) << "frame " << i;
      EXPECT_NEAR(r.lumen_gap_mm, 3.0, 0.6) << "frame " << i;
    }
  }
}

// A probe-sized label slice (224 x 224 over 40 x 40 mm) holding the pixels that `inside` accepts
// (x lateral, y depth, in mm from the top-left corner) as lumen (label 1).
std::vector<std::uint8_t> label_slice(const std::function<bool(double, double)>& inside) {
  const double px = 40.0 / 224;
  std::vector<std::uint8_t> s(224 * 224, 0);
  for (int r = 0; r < 224; ++r)
    for (int c = 0; c < 224; ++c)
      if (inside((c + 0.5) * px, (r + 0.5) * px)) s[r * 224 + c] = 1;
  return s;
}

TEST(LumenShape, ComponentsElongationAndGapOfTheLumen) {
  const sim::ProbeOptions probe;  // 40 x 40 mm, 224 x 224
  const double px = 40.0 / 224;
  const auto none = lumen_shape(label_slice([](double, double) { return false; }).data(), probe, 1);
  EXPECT_EQ(none.components, 0);
  EXPECT_EQ(none.elongation, 0.0f);
  EXPECT_EQ(none.gap_mm, 0.0f);
  EXPECT_EQ(none.area_mm2, 0.0f);
  // One disc: one component, round, of area pi r^2.
  const auto disc =
      lumen_shape(label_slice([](double x, double y) { return std::hypot(x - 20, y - 15) < 4; }).data(), probe, 1);
  EXPECT_EQ(disc.components, 1);
  EXPECT_NEAR(disc.elongation, 1.0, 0.02);
  EXPECT_EQ(disc.gap_mm, 0.0f);
  EXPECT_NEAR(disc.area_mm2, M_PI * 16.0, 0.02 * M_PI * 16.0);
  // An ellipse of semi-axes 6 (lateral) and 3 mm: elongation 2, the ratio of its axes.
  const auto ellipse = lumen_shape(
      label_slice([](double x, double y) { return std::pow((x - 20) / 6, 2) + std::pow((y - 15) / 3, 2) < 1; }).data(),
      probe, 1);
  EXPECT_EQ(ellipse.components, 1);
  EXPECT_NEAR(ellipse.elongation, 2.0, 0.05);
  // Two discs of radius 3 mm, centres 10 mm apart (a 4 mm wall gap), and a one-pixel speck far off:
  // three components; the gap is between the two largest (pixel centres: within a pixel of 4 mm).
  const auto two = lumen_shape(label_slice([&](double x, double y) {
                                 return std::hypot(x - 15, y - 15) < 3 || std::hypot(x - 25, y - 15) < 3 ||
                                        (std::abs(x - 35) < px && std::abs(y - 35) < px);
                               }).data(),
                               probe, 1);
  EXPECT_EQ(two.components, 3);
  EXPECT_NEAR(two.gap_mm, 4.0 + px / 2, px);
  EXPECT_GT(two.elongation, 1.5);
  // Other labels are not lumen.
  auto other = label_slice([](double x, double y) { return std::hypot(x - 20, y - 15) < 4; });
  for (auto& v : other) v = v ? 2 : 0;
  EXPECT_EQ(lumen_shape(other.data(), probe, 1).components, 0);
}

TEST(Expert, WaypointOffTheArteryIsAClearError) {
  Fixture fx;
  fx.subject.annotation.waypoints[2].position_mm = {0.0, 0.0, 100.0};  // beyond the volume
  fx.subject.annotation.waypoints[3].position_mm = {0.0, 0.0, 100.0};
  fx.subject.annotation.waypoints[4].position_mm = {0.0, 0.0, 100.0};
  try {
    make_subject_demos(fx.subject, fx.wf, fx.probe, fx.options, 7, 0);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(
        std::string(e.what()).find("the slice through the waypoint of stage 3 \"Examine bifurcation\" shows no lumen"),
        std::string::npos)
        << e.what();
  }
}

TEST(DemosOptions, ShippedConfigEqualsTheDefaults) {
  const auto file = config::load<DemosOptions>(test::source_dir() / "configs/demos/default.yaml");
  EXPECT_EQ(YAML::Dump(config::to_yaml(file)), YAML::Dump(config::to_yaml(DemosOptions{})));
  EXPECT_THROW(config::load<DemosOptions>(test::source_dir() / "configs/demos/default.yaml", {"expert.bogus=1"}),
               Error);
  EXPECT_THROW(config::load<DemosOptions>("", {"expert.perturbation.along_mm=-1"}), Error);
}

}  // namespace
}  // namespace ragruss::demo
