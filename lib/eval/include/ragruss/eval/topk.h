#pragma once
// Retrieval Top@k (DESIGN section 8): the table of one split (`ragruss eval-topk`) and the summary
// of a cross-validation over folds of the subjects (`ragruss cross-validate`). Torch-free: the
// retriever (lib/rag) answers the queries, this module scores and reports them.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace ragruss::eval {

// Retrieval quality as the paper reports it: relevant = same stage; Top@k = share of queries with a
// relevant context among the first k; per stage and the average over stages.
struct TopkReport {
  std::vector<std::string> stage_names;  // index s - 1
  std::vector<std::int64_t> queries_per_stage;
  std::vector<std::vector<double>> hit_rate;         // [k - 1][s - 1], fraction in [0, 1]
  std::vector<double> average;                       // [k - 1], mean over stages with queries
  std::vector<std::vector<std::int64_t>> confusion;  // [true s - 1][top-1 retrieved s - 1]
  // Per test subject (when the queries' subjects are given): how much of each stage's number one
  // subject carries. Subjects in order of first appearance.
  std::vector<std::string> subjects;
  std::vector<std::vector<std::int64_t>> subject_queries;            // [u][s - 1]
  std::vector<std::vector<std::vector<std::int64_t>>> subject_hits;  // [k - 1][u][s - 1]
  nlohmann::json to_json() const;  // {"per_stage", "average", "confusion", "stages"[, "per_subject"]}
  std::string to_markdown(const std::string& title) const;
  std::string confusion_csv() const;  // the top-1 confusion with a header row and column
};

// query_stages: Q 1-based stages; retrieved_stages: Q rows of at least kmax retrieved contexts'
// stages, best first; query_subjects: empty, or Q subject names for the per-subject breakdown.
TopkReport topk_report(const std::vector<int>& query_stages, const std::vector<std::vector<int>>& retrieved_stages,
                       const std::vector<std::string>& stage_names, int kmax,
                       const std::vector<std::string>& query_subjects = {});

// Subjects (sorted) dealt round-robin into `folds` test sets: fold f holds subjects f, f + K, ...
// Throws Error unless 2 <= folds <= subjects.size().
std::vector<std::vector<std::string>> subject_folds(const std::vector<std::string>& subjects, int folds);

struct CrossValidation {
  std::vector<std::vector<std::string>> fold_subjects;  // test subjects per fold
  std::vector<TopkReport> reports;                      // one per fold (with per-subject counts)
  // {"folds": [...], "mean": {"per_stage", "average"} (mean and sample sd over folds),
  //  "pooled": {"per_stage", "average"} (hits / queries over every fold), "per_subject": {...}}.
  nlohmann::ordered_json summary() const;
  std::string to_markdown() const;
};

}  // namespace ragruss::eval
