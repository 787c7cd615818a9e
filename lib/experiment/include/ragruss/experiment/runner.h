#pragma once
// `ragruss run`: executes an experiment's steps as child processes of the ragruss binary, each into
// <runs>/<experiment>/<step>/, skipping the steps whose inputs and arguments are unchanged.
//
// A step's key is the SHA-256 of: its subcommand, its resolved argument list (the experiment's folder
// written as a placeholder, so a moved runs folder keeps its keys), the contents of every
// file its arguments name (--config, recipes, YAML architectures; folders too), and the manifest.json
// hash of each input step (the content hash of a path step). The runner writes run_step.json (the
// key, the command line, the child's pid while it runs) before it starts the child; the child writes
// config.yaml and, last, manifest.json. So a step is
//   done     when its folder holds manifest.json and run_step.json of the same key: skipped;
//   unfinished when run_step.json has the same key but manifest.json is missing: run again in the
//            same folder, so the subcommand resumes where it supports it;
//   stale    when run_step.json holds another key (or --force): the folder is moved to
//            <step>.previous/ (replacing an older one) and the step runs afresh.
// A step whose input runs is run too. A non-empty folder without run_step.json, or one written by
// another experiment file, is an error before anything runs. <runs>/<experiment>/ also holds
// experiment.yaml (the file as run, after --set), run_summary.json (each step's action, reason and
// seconds) and .run.lock (one runner at a time). The ragruss binary itself is not part of the key.
#include <filesystem>
#include <iosfwd>
#include <string>
#include <vector>

#include "ragruss/experiment/experiment.h"

namespace ragruss::experiment {

struct ExperimentRequest {
  std::filesystem::path experiment_file;
  std::vector<std::string> sets;  // overrides of the experiment file (see load_experiment)
  std::string from_step;          // run this step and the ones after it ("" = from the first)
  std::string only_step;          // run only this step ("" = all); excludes from_step
  bool force = false;             // re-run every selected step even when done
  bool dry_run = false;           // print the plan; change nothing on disk
  std::filesystem::path runs_dir = "runs";
  std::filesystem::path binary;          // the ragruss executable the steps run (required)
  CommandTable commands;                 // its subcommands and flags (empty: not checked)
  std::vector<std::string> child_flags;  // appended to every step's command line, not part of the key
                                         // (--threads N, --quiet, --log-level L)
  std::ostream* out = nullptr;           // plan, progress and the children's output (null: std::cout)
};

enum class StepAction { kRun, kSkip, kPath, kNotSelected };
const char* action_name(StepAction a);  // "run", "skip", "path", "not selected"

struct StepOutcome {
  std::string name;
  StepAction action = StepAction::kRun;
  std::string reason;            // why (plan line)
  std::filesystem::path folder;  // <runs>/<experiment>/<step> (the path of a path step)
  std::string key;               // "" when not known at plan time (an input runs first)
  double seconds = 0;            // wall time of the child (0 when not run)
};

struct ExperimentSummary {
  std::string name;
  std::filesystem::path dir;       // <runs>/<experiment>
  std::vector<StepOutcome> steps;  // every step of the file, in order
  int ran = 0, skipped = 0;        // steps that ran (in a dry run: would run) / were skipped
  double seconds = 0;
};

// Plans (and unless dry_run, executes) the experiment. Errors in the file or the folders throw
// before any step runs; a failing step throws Error naming the step, its exit status and its log.
ExperimentSummary run_experiment(const ExperimentRequest& request);

// ---- pieces, exposed for tests ---------------------------------------------------------------

// SHA-256 of the contents of a file or of every file in a folder (relative names included).
std::string content_hash(const std::filesystem::path& path);

struct ChildResult {
  int exit_code = 0;  // the child's status (128 + signal when killed)
  int signal = 0;     // the signal that ended it, 0 if it exited
};
// Runs `argv` (argv[0] = the executable path) with stdout and stderr to a pipe; every line goes to
// `out` behind `prefix` and, unprefixed, to `log_file` (appended). `on_start(pid)` runs once the
// child exists. Throws Error when the executable cannot be started.
ChildResult run_child(const std::vector<std::string>& argv, const std::string& prefix, std::ostream& out,
                      const std::filesystem::path& log_file, const std::function<void(int pid)>& on_start = {});

}  // namespace ragruss::experiment
