#pragma once
// Expert demonstrations (DESIGN section 5): probe trajectories over a subject, with per-step
// perturbations, every frame labelled with the stage rules (stages.h) and rendered by the virtual
// probe. `ragruss demos` runs run_demos() over a folder of subjects.
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "ragruss/demo/frames.h"
#include "ragruss/demo/stages.h"
#include "ragruss/sim/probe.h"

namespace ragruss::volume {
struct Subject;
}
namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::demo {

// Per step, one uniform draw along the scan and one across the vessel. How a draw becomes a pose
// error is `mode` (ours): the paper only says perturbations are "added to the motion commands".
//   per_pose     each pose is the nominal pose plus that step's draw: the error never exceeds
//                along_mm / lateral_mm and does not carry over to the next step.
//   accumulated  each draw is added to the step's motion command and stays, so the pose error is the
//                running sum of the draws (a random walk). Along the scan the walk is left free: the
//                loop stops a phase on the probe's actual position (the forward scan once it is past
//                its end, the return once the actual pose shows the converged stage), so the scan
//                still ends where planned and only the number of steps varies. Across the vessel the
//                expert keeps the artery centred: the lateral error is clamped to +-max_lateral_mm
//                after each step (a draw pushing further out is cut at the bound, the next inward
//                draw moves the probe back).
struct PerturbationOptions {
  double along_mm = 0.3;          // per step, uniform in +-along_mm along the scan, mm, >= 0
  double lateral_mm = 0.2;        // per step, uniform in +-lateral_mm across the vessel, mm, >= 0
  std::string mode = "per_pose";  // (ours) "per_pose" or "accumulated", see above
  double max_lateral_mm = 1.0;    // (ours) accumulated only: bound of the lateral error, mm, >= 0
  template <class V>
  void fields(V& v);
};

// Short scans concentrate on under-represented stages: each is a cut of a freshly perturbed
// complete trajectory around the first frame of its target stage.
struct ShortScanOptions {
  int count = 20;  // per subject, [0, 1000]; assigned to `stages` in turn
  std::vector<std::string> stages = {"Transverse scan completed", "Return completed", "Longitudinal scan completed"};
  int steps_before = 6;  // frames kept before the target stage's first frame, [0, 1000]
  int steps_after = 5;   // frames kept after it, [0, 1000]
  int jitter_steps = 3;  // each end moves out by a uniform extra 0..jitter_steps frames, [0, 1000]
  template <class V>
  void fields(V& v);
};

struct ExpertOptions {
  int complete_scans = 3;          // per subject, [0, 100]
  double forward_beyond_mm = 4.0;  // the forward scan continues this far past the stage-4 waypoint, mm, >= 0
  // (ours) The return goes on this many `tracking backward` steps past its first frame at the Return
  // completed waypoint before the rotation starts there, [0, 100]; 0 = the paper's expert. Gives the
  // dataset's label_delay_steps frames of the stage to hold (datasets/README.md).
  int return_beyond_steps = 0;
  int longitudinal_frames = 4;   // frames held at the longitudinal view after the rotation, [0, 1000]
  double start_jitter_mm = 0.5;  // each scan starts uniformly within +-start_jitter_mm of the first waypoint, mm, >= 0
  double track_step_mm = 0.25;   // spacing of the lumen-centroid track the probe follows, mm, > 0
  int max_steps = 2000;          // safety limit per phase, [1, 100000]
  PerturbationOptions perturbation;
  ShortScanOptions short_scans;
  template <class V>
  void fields(V& v);
};

// Where the probe would sit on the skin to centre the lumen, as a function of the position along
// the scan: waypoints refined to the lumen-mask centroid, plus a re-centred track between them.
class LumenTrack {
 public:
  // Refines every waypoint (rotation 0 slice through it) and samples the track every
  // track_step_mm over [start_mm, end_mm]. Throws Error naming the subject and stage when the
  // slice through a waypoint holds no lumen.
  LumenTrack(const volume::Subject& subject, const StageRegions& regions, const sim::ProbeOptions& probe,
             double start_mm, double end_mm, double track_step_mm);
  // Refined footprint centre of waypoint `stage` (1-based), world mm.
  const Eigen::Vector3d& refined_waypoint(int stage) const { return refined_[stage - 1]; }
  // Footprint centre (world mm) that centres the lumen at `position_mm` along the scan.
  Eigen::Vector3d center_at(double position_mm) const;

 private:
  Eigen::Vector3d axis_;
  std::vector<Eigen::Vector3d> refined_;
  double start_mm_ = 0.0, step_mm_ = 1.0;
  std::vector<Eigen::Vector3d> track_;
};

// The lumen centroid offset of one label slice, along the probe's lateral axis (mm from the
// footprint centre). False when the slice holds no pixel of `lumen_label`.
// labels: (rows, columns) uint8, row-major.
bool lumen_centroid_offset_mm(const std::uint8_t* labels, const sim::ProbeOptions& probe, int lumen_label,
                              double& offset_mm);

// The shape of the lumen in one label slice (what the stage rules of the bifurcation decide on:
// divided lumens for stage 4, converged ones for stage 6), recorded per frame by the demonstrations.
struct LumenShape {
  int components = 0;       // 4-connected components of `lumen_label`
  float elongation = 0.0f;  // sqrt of the ratio of the principal second moments of all lumen pixels (mm); 0 when none
  float gap_mm = 0.0f;      // nearest distance between the two largest components (pixel centres); 0 when fewer than 2
  float area_mm2 = 0.0f;    // all lumen pixels x the pixel's area
};
// labels: (rows, columns) uint8, row-major, as Slicer::render_labels writes them.
LumenShape lumen_shape(const std::uint8_t* labels, const sim::ProbeOptions& probe, int lumen_label);

// One probe step of a trajectory before rendering.
struct PlannedStep {
  Eigen::Vector3d position_mm;  // footprint centre, world
  double rotation_deg = 0.0;
  MotionPhase phase = MotionPhase::forward;
  int stage = 0;
};

// A complete expert trajectory (forward, return, rotation, longitudinal) with perturbations drawn
// from Rng(seed, {subject_index, scan_index}) and applied as options.perturbation.mode says: the same
// arguments give the same steps, whatever the thread or call order. Throws Error for an unknown mode.
std::vector<PlannedStep> plan_complete_scan(const LumenTrack& track, const StageRegions& regions,
                                            const workflow::Workflow& wf, const ExpertOptions& options,
                                            std::uint64_t seed, std::uint64_t subject_index, std::uint64_t scan_index);

// Every scan of one subject (complete scans, then short scans), rendered. Frames are labelled
// with stage_at() on the perturbed pose and the motion phase; next API from the workflow table.
SubjectFrames make_subject_demos(const volume::Subject& subject, const workflow::Workflow& wf,
                                 const sim::ProbeOptions& probe, const ExpertOptions& options, std::uint64_t seed,
                                 std::uint64_t subject_index);

// ---- the `ragruss demos` step ---------------------------------------------------------------------
struct DemosOptions {
  std::string workflow = "configs/workflow/carotid.yaml";  // the stage table (shipped resource or path)
  sim::ProbeOptions probe;
  ExpertOptions expert;
  int deflate_level =
      1;  // zlib level of frames.h5 images, [1, 9] (speckle barely compresses harder: 1 is fastest and as small)
  int plot_width_px = 900;   // trajectory.png size, [200, 8000]
  int plot_height_px = 420;  // [150, 8000]
  template <class V>
  void fields(V& v);
};

struct DemosSummary {
  int subjects = 0;
  long frames = 0;
  long scans = 0;
  std::vector<long> stage_counts;  // index s - 1
};

// For every subject folder under subjects_dir: out_dir/<subject>/frames.h5 and trajectory.png,
// out_dir/summary.csv, config.yaml and manifest.json (counts per stage). Parallel over subjects.
struct DemosRequest {
  std::filesystem::path subjects_dir, out_dir;
  DemosOptions options;
  std::uint64_t seed = 0;  // the perturbations' streams (per subject)
  int threads = 0;         // <= 0: all cores; over subjects
};
DemosSummary run_demos(const DemosRequest& request);

// The trajectory plot (position along the vessel vs step, coloured by stage), PNG.
void write_trajectory_png(const std::filesystem::path& path, const SubjectFrames& frames, const StageRegions& regions,
                          int width_px, int height_px);

}  // namespace ragruss::demo
