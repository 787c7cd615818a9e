#pragma once
// The closed-loop examination (DESIGN section 9) on one subject, its metrics, and the
// `ragruss evaluate` step over a folder of subjects and a list of modes.
//
// The loop: the probe starts at the first refined waypoint (demo::LumenTrack), transverse. Each step
// t renders I_t with the virtual probe, pairs it with I_{t-D} (D = window_frames - 1; the earliest
// frame while fewer exist), asks the policy, and executes the decided API with the workflow's motion
// parameters: `translate` moves first_step_mm along `direction` after a change of motion and
// step_mm while it repeats, the footprint re-centred on the lumen (LumenTrack::centre_at), the
// rotation kept; `rotate` turns the probe by step_deg about its depth axis at the same footprint,
// never beyond max_deg; `stop` ends the examination. The loop also ends at loop.max_steps policy
// calls, or when a rendered frame's coverage falls below loop.min_coverage (the probe left the
// volume; that frame is not shown to the policy).
//
// Invalid answers (ours): a stage outside 1..N counts as a wrong prediction (and the next step's
// previous_stage is 0); an API outside the workflow's list is counted as invalid and the probe
// repeats the last executed motion (at the first step it holds still; a repeated translation moves
// step_mm). Either makes the step an invalid answer.
//
// Ground truth per step: demo::stage_at on the actual pose (position along the scan, rotation) and
// the motion phase implied by the motions executed before the step (phase_after_motion in
// policy.h), the same rules as the demonstrations.
//
// Metrics, as the paper defines them, with our reading where it is silent:
//  - duration stages (1-3): steps whose truth is s and prediction s / steps whose truth is s; a stage
//    the examination never reached scores 0 (ours: it was not examined).
//  - Transverse scan completed / Return completed (pass/fail, ours where the paper is terse): the
//    first step at which the policy predicts the stage lies inside its ground-truth region (probe at
//    or past the labelled waypoint in that stage's phase). The examination acts on that first
//    recognition (it turns back, it starts rotating), so an early call fails even if a later one is
//    right, and a waypoint passed without ever being recognised fails.
//  - Longitudinal scan completed (pass/fail, ours): the examination ended by `stop` (not the step
//    limit, not leaving the volume), its final view is longitudinal (ground truth of the last step is
//    that stage: rotation at max_deg) and the artery is clearly visible in it: the lumen label covers
//    at least metrics.min_lumen_share of the final frame's pixels.
//  Per subject: these six values and their mean; per mode: the mean over subjects of each column,
//  and the mean of the columns. Leaving the volume is counted as a failed examination (outcome
//  "left_volume", Longitudinal scan completed fails; the steps before it still count).
#include <array>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ragruss/demo/stages.h"
#include "ragruss/eval/policy.h"
#include "ragruss/sim/probe.h"

namespace ragruss::eval {

inline constexpr const char* kResultFormat = "ragruss.closed_loop";
inline constexpr int kResultFormatVersion = 1;

// The window of the built-in policies (the carotid recipe's window_frames).
inline constexpr int kBuiltinWindowFrames = 5;

struct LoopOptions {
  // I_{t-D} with D = window_frames - 1, [2, 1000]; 0 = the window the policies were trained on
  // (EvaluateRequest::policy_window_frames: a bundle's dataset window), 5 for the built-in policies.
  int window_frames = 0;
  int max_steps = 400;          // policy calls per examination, [1, 100000]
  double min_coverage = 0.5;    // a frame with less of its pixels inside the volume ends the run, (0, 1] (ours)
  double track_step_mm = 0.25;  // spacing of the lumen-centroid track the probe follows, mm, > 0
  template <class V>
  void fields(V& v);
};

// loop.window_frames resolved: its value, or for 0 the policies' window (policy_window_frames > 0),
// else kBuiltinWindowFrames. 1 (no frame before I_t) throws Error naming the key.
int resolved_window_frames(const LoopOptions& loop, int policy_window_frames);

struct MetricOptions {
  // Scored by duration (recognised steps / annotated steps), in table order.
  std::vector<std::string> duration_stages = {"Examine CCA proximal", "Examine CCA distal", "Examine bifurcation"};
  // Scored pass/fail by the first recognition inside the region, in table order.
  std::vector<std::string> recognition_stages = {"Transverse scan completed", "Return completed"};
  // Scored pass/fail by the final view.
  std::string final_view_stage = "Longitudinal scan completed";
  double min_lumen_share = 0.02;  // lumen pixels / frame pixels in the final view, [0, 1] (ours)
  template <class V>
  void fields(V& v);
};

struct EvaluateOptions {
  std::string workflow = "configs/workflow/carotid.yaml";  // the stage table (shipped resource or path)
  sim::ProbeOptions probe;                                 // must match the demonstrations' probe
  LoopOptions loop;
  MetricOptions metrics;
  std::string reference = "configs/eval/paper_table3.yaml";  // the paper's Table III; "" = none
  int plot_width_px = 900;                                   // trajectory.png plot size, [200, 8000]
  int plot_height_px = 420;                                  // [150, 8000]
  int thumbnail_px = 96;  // one frame per predicted stage under the plot, [0, 512]; 0 = none
  template <class V>
  void fields(V& v);
};

// One executed step.
struct StepRecord {
  int step = 0;
  std::array<double, 3> position_mm{0, 0, 0};  // footprint centre, world
  double along_mm = 0.0;                       // position along the scan (StageRegions::position_mm)
  double rotation_deg = 0.0;
  demo::MotionPhase phase = demo::MotionPhase::forward;
  double coverage = 0.0;
  int truth = 0;            // ground-truth stage
  Decision decision;        // as the policy answered
  int stage = 0;            // the parsed stage (0 when invalid)
  int executed_api = -1;    // what the probe did after the step (-1: held still)
  bool invalid = false;     // invalid stage or API
  double latency_ms = 0.0;  // around the policy call (steady_clock)
};

struct LoopResult {
  std::string subject;
  std::string outcome;  // "stop", "step_limit", "left_volume"
  std::vector<StepRecord> steps;
  double final_lumen_share = 0.0;                 // of the last shown frame
  demo::StageRegions regions;                     // where the subject's stages begin (for the details' margins)
  std::vector<std::vector<std::uint8_t>> frames;  // I_t per step, (rows, cols) uint8
};

// Runs one examination. Throws Error (naming the subject) for a subject whose first waypoint shows
// no lumen; policy exceptions propagate with the subject and step added.
LoopResult run_closed_loop(const volume::Subject& subject, const workflow::Workflow& wf, const EvaluateOptions& options,
                           const Policy& policy);

// The metrics of one examination: {"per_stage": {stage: x}, "average", "steps", "invalid_answers",
// "outcome", "latency_ms": {"median", "p95"}, "details", ...}; fractions in [0, 1]. "details" per
// duration stage: annotated_steps, recognised_steps, first_annotated_step, first_predicted_step and
// entry_offset_steps (first predicted minus first annotated; negative: answered early; null when
// either is missing). Per recognition stage: first_predicted_step, truth_there (the true stage at that
// step), truth_steps (steps inside the region) and waypoint_margin_mm: how far the probe was past the
// stage's waypoint, along its phase's motion, when the stage was first answered (negative: that many
// mm short of it, an early answer; null when never answered, or for a stage of a phase that does not
// translate, or when result.regions does not hold the stage). The final-view stage: outcome,
// final_truth, final_lumen_share and final_rotation_deg (the probe's rotation at the last step).
nlohmann::json score(const LoopResult& result, const workflow::Workflow& wf, const MetricOptions& metrics);
// The table's columns: duration stages, recognition stages, the final-view stage.
std::vector<std::string> metric_columns(const MetricOptions& metrics);

// ---- the `ragruss evaluate` step ------------------------------------------------------------------
struct EvaluateRequest {
  std::filesystem::path subjects_dir;    // folder of subject folders (`ragruss phantom` layout)
  std::vector<std::string> subject_ids;  // subset by folder name / subject id; empty = every subject
  std::filesystem::path out_dir;
  std::vector<std::string> modes;        // e.g. {"oracle"}; each must be in known_modes
  PolicyFactory factory;                 // empty = builtin_policy_factory()
  std::vector<std::string> known_modes;  // empty = builtin_modes()
  EvaluateOptions options;
  std::uint64_t seed = 0;                     // recorded, passed to the factory
  int threads = 0;                            // over subjects; <= 0 all cores
  std::vector<std::filesystem::path> inputs;  // further inputs for the manifest (e.g. a bundle); their paths are
                                              // part of the resume fingerprint
  // The dataset window the policies were trained on (a bundle's ask.yaml window_frames); 0 = none.
  // options.loop.window_frames 0 takes it; another value is used as given, with a warning.
  int policy_window_frames = 0;
  // Also write every step's I_t as <mode>/<subject>/frames/<step, 4 digits>.png (8-bit grayscale, the
  // probe's size), to replay an examination elsewhere (`ask --serve --policy`) or inspect it.
  bool save_frames = false;
  std::string policy_fingerprint;  // identifies the policies' weights (e.g. the bundle manifest's SHA-256): a
                                   // different value recomputes finished (mode, subject) runs
};

struct EvaluateSummary {
  nlohmann::json table;  // the closed_loop.json content
  int subjects = 0;
  int evaluated = 0;  // (mode, subject) runs done now
  int resumed = 0;    // finished ones found and skipped
};

// Writes into out_dir: config.yaml first; per mode and subject <mode>/<subject>/{steps.jsonl,
// trajectory.png, result.json} (result.json last, atomically: a run with it is finished and is
// skipped when the same configuration runs again; another configuration recomputes it);
// closed_loop.json, closed_loop.md (Table III layout, the reference rows beside ours); manifest.json
// last. Parallel over subjects; everything but latencies is the same whatever the thread count.
EvaluateSummary run_evaluate(const EvaluateRequest& request);

// Adds the built-in policies to a request: their modes go to the built-in factory, the others to
// the request's factory (if any).
void add_builtin_policies(EvaluateRequest& request);

}  // namespace ragruss::eval
