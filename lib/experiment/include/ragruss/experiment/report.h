#pragma once
// report.md of a `ragruss run`: what ran, what the steps measured and how to repeat it, gathered
// generically from the experiment folder (no code per step):
//   - each step's command, this run's action and why, and its wall time (run_step.json: the time of
//     the run that produced the folder, so a skipped step keeps its measured time);
//   - dataset counts: every step whose manifest.json `info` holds `stage_counts` (ragruss dataset):
//     subjects, windows and per-stage counts of each dataset and split;
//   - the tables steps wrote, found by file name in each step folder (kReportTables: Top@k,
//     cross-validation, open-loop answers, closed loop), headings demoted under the step's, and
//     links to the figures (PNG files) in the step folders;
//   - the environment (ragruss version and git hash, threads, torch's BLAS / LAPACK, CPU model) and
//     the command lines that reproduce the run and each step.
#include <filesystem>
#include <string>
#include <vector>

#include "ragruss/experiment/runner.h"

namespace ragruss::experiment {

// Table files a step folder may hold, copied into the report in this order.
inline const std::vector<std::string> kReportTables = {"topk.md", "summary.md", "answers.md", "closed_loop.md"};
inline constexpr std::size_t kReportMaxFigures = 24;  // PNG links per step (the rest are counted)

struct ReportRequest {
  std::string experiment_name;
  std::string experiment_file;        // as given to `ragruss run`
  std::filesystem::path dir;          // <runs>/<experiment>: step folders, run_summary.json; report.md goes here
  std::vector<StepOutcome> steps;     // every step of the file, in order
  std::vector<std::string> commands;  // each step's subcommand ("" for a path step), same order
  std::string reproduce;              // the `ragruss run ...` command line that repeats this run
  std::string info_text;              // output of `ragruss info` (version line, threads, torch build); may be ""
  std::string threads;                // the steps' --threads ("" = all cores)
  std::string error;                  // why the run stopped ("" when it finished)
};

// The report as markdown. Missing or unreadable step files are left out, never an error.
std::string render_report(const ReportRequest& request);

// Writes render_report to <dir>/report.md (atomically) and returns its path.
std::filesystem::path write_report(const ReportRequest& request);

// The CPU model and logical CPU count from /proc/cpuinfo ("AMD EPYC, 2 logical CPUs"); "" if unknown.
std::string cpu_description();

}  // namespace ragruss::experiment
