// Cross-validation's folds and its summary over the folds' Top@k reports.
#include <cmath>
#include <cstdint>
#include <iomanip>
#include <sstream>

#include "ragruss/core/error.h"
#include "ragruss/eval/topk.h"

namespace ragruss::eval {

std::vector<std::vector<std::string>> subject_folds(const std::vector<std::string>& subjects, int folds) {
  RAGRUSS_CHECK(folds >= 2 && static_cast<std::size_t>(folds) <= subjects.size(),
                "folds: " << folds << " needs 2 to " << subjects.size() << " (one per subject at most; the demos hold "
                          << subjects.size() << " subjects)");
  std::vector<std::vector<std::string>> out(static_cast<std::size_t>(folds));
  for (std::size_t i = 0; i < subjects.size(); ++i) out[i % out.size()].push_back(subjects[i]);
  return out;
}

namespace {

struct Stat {
  double mean = 0.0, sd = 0.0;
  int n = 0;
};

Stat stat_of(const std::vector<double>& v) {
  Stat s;
  s.n = static_cast<int>(v.size());
  if (v.empty()) return s;
  for (double x : v) s.mean += x;
  s.mean /= static_cast<double>(v.size());
  if (v.size() > 1) {
    double ss = 0.0;
    for (double x : v) ss += (x - s.mean) * (x - s.mean);
    s.sd = std::sqrt(ss / static_cast<double>(v.size() - 1));
  }
  return s;
}

// Pooled hits per [k - 1][s - 1] and queries per [s - 1], summed over every fold's subjects.
struct Pooled {
  std::vector<std::int64_t> queries;
  std::vector<std::vector<std::int64_t>> hits;
};

Pooled pool(const std::vector<TopkReport>& reports) {
  Pooled p;
  const std::size_t stages = reports.at(0).stage_names.size(), kmax = reports.at(0).hit_rate.size();
  p.queries.assign(stages, 0);
  p.hits.assign(kmax, std::vector<std::int64_t>(stages, 0));
  for (const auto& r : reports)
    for (std::size_t u = 0; u < r.subjects.size(); ++u)
      for (std::size_t s = 0; s < stages; ++s) {
        p.queries[s] += r.subject_queries[u][s];
        for (std::size_t k = 0; k < kmax; ++k) p.hits[k][s] += r.subject_hits[k][u][s];
      }
  return p;
}

double pooled_average(const Pooled& p, std::size_t k) {
  double sum = 0.0;
  int n = 0;
  for (std::size_t s = 0; s < p.queries.size(); ++s)
    if (p.queries[s] > 0) {
      sum += static_cast<double>(p.hits[k][s]) / static_cast<double>(p.queries[s]);
      ++n;
    }
  return n ? sum / n : 0.0;
}

std::string top_key(std::size_t k) { return "top" + std::to_string(k + 1); }

}  // namespace

nlohmann::ordered_json CrossValidation::summary() const {
  RAGRUSS_CHECK(!reports.empty() && reports.size() == fold_subjects.size(), "cross-validation: no fold reports");
  const auto& names = reports[0].stage_names;
  const std::size_t kmax = reports[0].hit_rate.size();
  nlohmann::ordered_json j;
  j["folds"] = nlohmann::ordered_json::array();
  for (std::size_t f = 0; f < reports.size(); ++f) {
    nlohmann::ordered_json e;
    e["fold"] = f;
    e["test_subjects"] = fold_subjects[f];
    e["average"] = nlohmann::ordered_json::object();
    for (std::size_t k = 0; k < kmax; ++k) e["average"][top_key(k)] = reports[f].average[k];
    e["per_stage"] = nlohmann::ordered_json::object();
    for (std::size_t s = 0; s < names.size(); ++s) {
      nlohmann::ordered_json st{{"queries", reports[f].queries_per_stage[s]}};
      for (std::size_t k = 0; k < kmax; ++k) st[top_key(k)] = reports[f].hit_rate[k][s];
      e["per_stage"][names[s]] = st;
    }
    j["folds"].push_back(e);
  }
  // Mean and spread over folds (a stage counts in the folds where it has queries).
  nlohmann::ordered_json mean_stage = nlohmann::ordered_json::object(), mean_avg = nlohmann::ordered_json::object();
  for (std::size_t s = 0; s < names.size(); ++s) {
    nlohmann::ordered_json st;
    for (std::size_t k = 0; k < kmax; ++k) {
      std::vector<double> v;
      for (const auto& r : reports)
        if (r.queries_per_stage[s] > 0) v.push_back(r.hit_rate[k][s]);
      const Stat x = stat_of(v);
      st[top_key(k)] = x.mean;
      st[top_key(k) + "_sd"] = x.sd;
      st["folds"] = x.n;
    }
    mean_stage[names[s]] = st;
  }
  for (std::size_t k = 0; k < kmax; ++k) {
    std::vector<double> v;
    for (const auto& r : reports) v.push_back(r.average[k]);
    const Stat x = stat_of(v);
    mean_avg[top_key(k)] = x.mean;
    mean_avg[top_key(k) + "_sd"] = x.sd;
  }
  j["mean"] = {{"per_stage", mean_stage}, {"average", mean_avg}};
  // Pooled over every query of every fold.
  const Pooled p = pool(reports);
  nlohmann::ordered_json pooled_stage = nlohmann::ordered_json::object(), pooled_avg = nlohmann::ordered_json::object();
  for (std::size_t s = 0; s < names.size(); ++s) {
    nlohmann::ordered_json st{{"queries", p.queries[s]}};
    for (std::size_t k = 0; k < kmax; ++k)
      st[top_key(k)] = p.queries[s] ? static_cast<double>(p.hits[k][s]) / static_cast<double>(p.queries[s]) : 0.0;
    pooled_stage[names[s]] = st;
  }
  for (std::size_t k = 0; k < kmax; ++k) pooled_avg[top_key(k)] = pooled_average(p, k);
  j["pooled"] = {{"per_stage", pooled_stage}, {"average", pooled_avg}};
  // Per subject: each is a test subject in exactly one fold.
  nlohmann::ordered_json per_subject = nlohmann::ordered_json::object();
  for (std::size_t f = 0; f < reports.size(); ++f) {
    const auto& r = reports[f];
    for (std::size_t u = 0; u < r.subjects.size(); ++u) {
      nlohmann::ordered_json e{{"fold", f}};
      for (std::size_t s = 0; s < names.size(); ++s) {
        if (r.subject_queries[u][s] == 0) continue;
        nlohmann::ordered_json st{{"queries", r.subject_queries[u][s]}};
        for (std::size_t k = 0; k < kmax; ++k) st[top_key(k)] = r.subject_hits[k][u][s];
        e[names[s]] = st;
      }
      per_subject[r.subjects[u]] = e;
    }
  }
  j["per_subject"] = per_subject;
  return j;
}

std::string CrossValidation::to_markdown() const {
  const nlohmann::ordered_json j = summary();
  const auto& names = reports[0].stage_names;
  const std::size_t kmax = reports[0].hit_rate.size();
  std::size_t subjects = 0;
  for (const auto& f : fold_subjects) subjects += f.size();
  std::ostringstream os;
  os << std::fixed << std::setprecision(1);
  os << "# Retrieval Top@k, " << reports.size() << "-fold cross-validation by subject\n\n"
     << subjects << " subjects in " << reports.size()
     << " folds; each fold's subjects are the queries against a retriever and database trained on all the others. "
        "Mean +- sd over folds, and pooled over every query.\n\n| stage | queries |";
  for (std::size_t k = 0; k < kmax; ++k) os << " Top@" << k + 1 << " mean +- sd (%) |";
  for (std::size_t k = 0; k < kmax; ++k) os << " Top@" << k + 1 << " pooled (%) |";
  os << "\n|---|---:|";
  for (std::size_t k = 0; k < 2 * kmax; ++k) os << "---:|";
  os << "\n";
  auto cells = [&](const nlohmann::ordered_json& mean, const nlohmann::ordered_json& pooled) {
    for (std::size_t k = 0; k < kmax; ++k)
      os << " " << 100.0 * mean[top_key(k)].get<double>() << " +- " << 100.0 * mean[top_key(k) + "_sd"].get<double>()
         << " |";
    for (std::size_t k = 0; k < kmax; ++k) os << " " << 100.0 * pooled[top_key(k)].get<double>() << " |";
  };
  for (const auto& name : names) {
    os << "| " << name << " | " << j["pooled"]["per_stage"][name]["queries"].get<std::int64_t>() << " |";
    cells(j["mean"]["per_stage"][name], j["pooled"]["per_stage"][name]);
    os << "\n";
  }
  os << "| **average** | |";
  cells(j["mean"]["average"], j["pooled"]["average"]);
  os << "\n\n## Folds\n\n| fold | test subjects |";
  for (std::size_t k = 0; k < kmax; ++k) os << " Top@" << k + 1 << " (%) |";
  os << " worst stage (Top@1 %) |\n|---:|---|";
  for (std::size_t k = 0; k < kmax; ++k) os << "---:|";
  os << "---|\n";
  for (std::size_t f = 0; f < reports.size(); ++f) {
    const auto& r = reports[f];
    os << "| " << f << " | ";
    for (std::size_t i = 0; i < fold_subjects[f].size(); ++i) os << (i ? ", " : "") << fold_subjects[f][i];
    os << " |";
    for (std::size_t k = 0; k < kmax; ++k) os << " " << 100.0 * r.average[k] << " |";
    std::size_t worst = names.size();
    for (std::size_t s = 0; s < names.size(); ++s)
      if (r.queries_per_stage[s] > 0 && (worst == names.size() || r.hit_rate[0][s] < r.hit_rate[0][worst])) worst = s;
    if (worst < names.size()) os << " " << names[worst] << " (" << 100.0 * r.hit_rate[0][worst] << ")";
    os << " |\n";
  }
  os << "\n## Top-1 per subject (hits / queries)\n\n| subject | fold |";
  for (std::size_t s = 0; s < names.size(); ++s) os << " " << s + 1 << " |";
  os << "\n|---|---:|";
  for (std::size_t s = 0; s < names.size(); ++s) os << "---:|";
  os << "\n";
  for (const auto& [subject, e] : j["per_subject"].items()) {
    os << "| " << subject << " | " << e["fold"].get<std::size_t>() << " |";
    for (const auto& name : names)
      if (e.contains(name))
        os << " " << e[name]["top1"].get<std::int64_t>() << "/" << e[name]["queries"].get<std::int64_t>() << " |";
      else
        os << " |";
    os << "\n";
  }
  os << "\nStage columns: ";
  for (std::size_t s = 0; s < names.size(); ++s) os << (s ? ", " : "") << s + 1 << " " << names[s];
  os << ".\n";
  return os.str();
}

}  // namespace ragruss::eval
