// `ragruss evaluate`: the closed-loop examination on held-out subjects (DESIGN section 9).
#include <algorithm>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "cli.h"
#include "ragruss/bundle/policy.h"
#include "ragruss/core/fileio.h"
#include "ragruss/eval/closed_loop.h"

namespace {

struct EvaluateArgs {
  std::string subjects;
  std::string modes = "oracle";
  std::string subject_ids;
  std::string bundle;
  std::int64_t max_new_tokens = 48;
  bool no_prefix_cache = false;
  bool no_frame_cache = false;
  bool save_frames = false;
};

std::vector<std::string> split_list(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

// The one place that maps modes to policies: the built-in reference policies here; model modes
// (rag-only, vlm-only, rag@1, rag@2 from a bundle) are added to the request's factory and
// known_modes before add_builtin_policies.
void add_policies(ragruss::eval::EvaluateRequest& request, const EvaluateArgs& args) {
  if (!args.bundle.empty()) {
    auto loaded = ragruss::bundle::Assistant::load(args.bundle);
    loaded.set_prefix_cache(!args.no_prefix_cache);
    loaded.set_frame_cache(!args.no_frame_cache);
    auto assistant = std::make_shared<const ragruss::bundle::Assistant>(std::move(loaded));
    request.factory = ragruss::bundle::bundle_policy_factory(assistant, args.max_new_tokens);
    request.known_modes = ragruss::bundle::bundle_modes();
    for (const auto& m : request.modes)
      if (ragruss::bundle::is_bundle_mode(m) &&
          std::find(request.known_modes.begin(), request.known_modes.end(), m) == request.known_modes.end())
        request.known_modes.push_back(m);  // rag@K for any K in 1..16
    request.policy_window_frames = assistant->window_frames();
    request.policy_fingerprint =
        ragruss::sha256_file(std::filesystem::path(args.bundle) / ragruss::bundle::kManifestFile);
    request.inputs.push_back(args.bundle);
  }
  ragruss::eval::add_builtin_policies(request);
}

void setup(ragruss::app::Command& cmd) {
  static EvaluateArgs args;
  cmd.add_out(
      "output folder: closed_loop.{json,md}, <mode>/<subject>/{steps.jsonl, trajectory.png, result.json, frames/ with "
      "--save-frames}, config.yaml, "
      "manifest.json (a killed run resumes: finished subjects are skipped)");
  cmd.add_seed(0, "seed passed to the policies (the built-in ones are deterministic)");
  cmd.add_input_dir("--subjects", args.subjects, "folder of subject folders (e.g. `ragruss phantom` output)");
  cmd.app
      ->add_option(
          "--modes", args.modes,
          "comma-separated policy modes (built in: oracle, always-wrong; with --bundle: rag-only, vlm-only, "
          "rag@1, rag@2, rag-only@K (ours: the stage most of the top K contexts name), and "
          "vlm-only+constrained / rag@K+constrained for the workflow-constrained answers, +consistent in its place for "
          "constrained answers whose explanation and API are the answered stage's, +consistent-back for those that "
          "may also step back to the stage before where the two move the probe alike; +confirm after any "
          "of them (ours): a new stage counts once two consecutive answers name it; +confirmN (N in 2..8): once two "
          "of the last N answers do; -motion after either (+confirm-motion): only a new stage with another next API "
          "(a turn, rotation or stop) waits, one that moves the probe as the held stage does counts at once; "
          "+retract before any +confirm (ours): on the step after a stage that moves the probe as the one before it "
          "was entered (CCA distal, bifurcation), ask again with that earlier stage as the previous one and go back "
          "to it if the answer names it; +retractN (N in 1..8): on the first N steps)")
      ->capture_default_str();
  cmd.app
      ->add_option("--bundle", args.bundle,
                   "bundle folder (ragruss export): adds the modes rag-only, vlm-only, rag@1, rag@2 (rag@K for any K)")
      ->check(CLI::ExistingDirectory);
  cmd.app->add_option("--max-new-tokens", args.max_new_tokens, "per generated answer (bundle modes)")
      ->capture_default_str();
  cmd.app->add_flag("--no-prefix-cache", args.no_prefix_cache,
                    "recompute the prompt's fixed beginning every step (latency ablation; answers are the same)");
  cmd.app->add_flag("--no-frame-cache", args.no_frame_cache,
                    "project the contexts' frames again every step instead of keeping them by frame id (latency "
                    "ablation; answers are the same)");
  cmd.app->add_flag("--save-frames", args.save_frames,
                    "also write every step's frame I_t as <mode>/<subject>/frames/NNNN.png (to replay an examination "
                    "through `ask --serve --policy`, or to look at it)");
  cmd.app->add_option("--subject-ids", args.subject_ids,
                      "comma-separated subject folder names (default: every subject)");
  cmd.run = [&cmd] {
    ragruss::eval::EvaluateRequest request;
    request.subjects_dir = args.subjects;
    request.out_dir = cmd.common.out;
    request.modes = split_list(args.modes);
    request.save_frames = args.save_frames;
    request.subject_ids = split_list(args.subject_ids);
    // Options: struct defaults (= configs/eval/closed_loop.yaml) <- --config <- --set.
    request.options = cmd.options<ragruss::eval::EvaluateOptions>();
    request.seed = cmd.common.seed;
    request.threads = cmd.common.threads;
    add_policies(request, args);
    const auto summary = ragruss::eval::run_evaluate(request);
    for (const auto& mode : request.modes) {
      const auto& m = summary.table["modes"][mode];
      std::cout << mode << ": average " << std::fixed << std::setprecision(1) << m["average"].get<double>() * 100.0
                << " % over " << summary.subjects << " subjects (" << m["failures"].get<long>() << " failed, "
                << m["invalid_answers"].get<long>() << " invalid answers in " << m["steps"].get<long>() << " steps)\n";
    }
    std::cout << "table: " << (std::filesystem::path(cmd.common.out) / "closed_loop.md").string() << "\n";
  };
}

const ragruss::app::Registration reg{"evaluate", "closed-loop examination of policies on held-out subjects (Table III)",
                                     setup, 90};

}  // namespace
