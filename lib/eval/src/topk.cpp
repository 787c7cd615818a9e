#include "ragruss/eval/topk.h"

#include <cmath>
#include <cstdint>
#include <iomanip>
#include <map>
#include <sstream>

#include "ragruss/core/error.h"

namespace ragruss::eval {

TopkReport topk_report(const std::vector<int>& query_stages, const std::vector<std::vector<int>>& retrieved_stages,
                       const std::vector<std::string>& stage_names, int kmax,
                       const std::vector<std::string>& query_subjects) {
  const int S = static_cast<int>(stage_names.size());
  RAGRUSS_CHECK(retrieved_stages.size() == query_stages.size(), "topk_report: " << retrieved_stages.size()
                                                                                << " retrieved rows for "
                                                                                << query_stages.size() << " queries");
  for (const auto& row : retrieved_stages)
    RAGRUSS_CHECK(static_cast<int>(row.size()) >= kmax,
                  "topk_report: " << row.size() << " retrieved contexts in a row, need " << kmax);
  RAGRUSS_CHECK(query_subjects.empty() || query_subjects.size() == query_stages.size(),
                "topk_report: " << query_subjects.size() << " subjects for " << query_stages.size() << " queries");
  TopkReport r;
  r.stage_names = stage_names;
  r.queries_per_stage.assign(S, 0);
  r.hit_rate.assign(kmax, std::vector<double>(S, 0.0));
  r.confusion.assign(S, std::vector<std::int64_t>(S, 0));
  const auto& ra = retrieved_stages;
  std::vector<std::vector<std::int64_t>> hits(kmax, std::vector<std::int64_t>(S, 0));
  r.subject_hits.assign(kmax, {});
  std::map<std::string, std::size_t> subject_index;
  for (std::size_t i = 0; i < query_stages.size(); ++i) {
    const int s = query_stages[i];
    RAGRUSS_CHECK(s >= 1 && s <= S, "topk_report: query stage " << s << " out of range");
    r.queries_per_stage[s - 1]++;
    std::size_t u = 0;
    if (!query_subjects.empty()) {
      const auto [it, added] = subject_index.emplace(query_subjects[i], r.subjects.size());
      if (added) {
        r.subjects.push_back(query_subjects[i]);
        r.subject_queries.emplace_back(S, 0);
        for (auto& h : r.subject_hits) h.emplace_back(S, 0);
      }
      u = it->second;
      r.subject_queries[u][s - 1]++;
    }
    const auto top1 = ra[i][0];
    if (top1 >= 1 && top1 <= S) r.confusion[s - 1][top1 - 1]++;
    bool hit = false;
    for (int k = 0; k < kmax; ++k) {
      hit = hit || ra[i][static_cast<std::size_t>(k)] == s;
      if (!hit) continue;
      hits[k][s - 1]++;
      if (!query_subjects.empty()) r.subject_hits[k][u][s - 1]++;
    }
  }
  r.average.assign(kmax, 0.0);
  for (int k = 0; k < kmax; ++k) {
    int with_queries = 0;
    for (int s = 0; s < S; ++s) {
      if (!r.queries_per_stage[s]) continue;
      r.hit_rate[k][s] = static_cast<double>(hits[k][s]) / r.queries_per_stage[s];
      r.average[k] += r.hit_rate[k][s];
      ++with_queries;
    }
    if (with_queries) r.average[k] /= with_queries;
  }
  return r;
}

nlohmann::json TopkReport::to_json() const {
  nlohmann::json per_stage = nlohmann::json::object(), avg = nlohmann::json::object();
  for (std::size_t s = 0; s < stage_names.size(); ++s) {
    nlohmann::json e;
    for (std::size_t k = 0; k < hit_rate.size(); ++k) e["top" + std::to_string(k + 1)] = hit_rate[k][s];
    e["queries"] = queries_per_stage[s];
    per_stage[stage_names[s]] = e;
  }
  for (std::size_t k = 0; k < average.size(); ++k) avg["top" + std::to_string(k + 1)] = average[k];
  nlohmann::json out{{"per_stage", per_stage}, {"average", avg}, {"confusion", confusion}, {"stages", stage_names}};
  if (!subjects.empty()) {
    nlohmann::json per_subject = nlohmann::json::object();
    for (std::size_t u = 0; u < subjects.size(); ++u) {
      nlohmann::json su = nlohmann::json::object();
      for (std::size_t s = 0; s < stage_names.size(); ++s) {
        const auto n = subject_queries[u][s];
        if (!n) continue;
        nlohmann::json e{{"queries", n}};
        for (std::size_t k = 0; k < subject_hits.size(); ++k)
          e["top" + std::to_string(k + 1)] = static_cast<double>(subject_hits[k][u][s]) / static_cast<double>(n);
        su[stage_names[s]] = e;
      }
      per_subject[subjects[u]] = su;
    }
    out["per_subject"] = per_subject;
  }
  return out;
}

std::string TopkReport::to_markdown(const std::string& title) const {
  std::ostringstream os;
  os << std::fixed << std::setprecision(1);
  os << "# " << title << "\n\n| stage | queries |";
  for (std::size_t k = 0; k < hit_rate.size(); ++k) os << " Top@" << k + 1 << " (%) |";
  os << "\n|---|---:|";
  for (std::size_t k = 0; k < hit_rate.size(); ++k) os << "---:|";
  os << "\n";
  for (std::size_t s = 0; s < stage_names.size(); ++s) {
    os << "| " << stage_names[s] << " | " << queries_per_stage[s] << " |";
    for (std::size_t k = 0; k < hit_rate.size(); ++k) os << " " << 100.0 * hit_rate[k][s] << " |";
    os << "\n";
  }
  os << "| **average** | |";
  for (double a : average) os << " **" << 100.0 * a << "** |";
  os << "\n\n## Top-1 confusion (rows: query stage, columns: retrieved stage)\n\n|  |";
  for (std::size_t s = 0; s < stage_names.size(); ++s) os << " " << s + 1 << " |";
  os << "\n|---|";
  for (std::size_t s = 0; s < stage_names.size(); ++s) os << "---:|";
  os << "\n";
  for (std::size_t s = 0; s < stage_names.size(); ++s) {
    os << "| " << s + 1 << " " << stage_names[s] << " |";
    for (auto c : confusion[s]) os << " " << c << " |";
    os << "\n";
  }
  if (!subjects.empty()) {
    // A stage's number is the pooled hits of a few subjects: show each one's share.
    os << "\n## Top-1 per test subject (hits / queries)\n\n| stage |";
    for (const auto& u : subjects) os << " " << u << " |";
    os << "\n|---|";
    for (std::size_t u = 0; u < subjects.size(); ++u) os << "---:|";
    os << "\n";
    for (std::size_t s = 0; s < stage_names.size(); ++s) {
      os << "| " << stage_names[s] << " |";
      for (std::size_t u = 0; u < subjects.size(); ++u) {
        if (subject_queries[u][s])
          os << " " << subject_hits[0][u][s] << " / " << subject_queries[u][s] << " |";
        else
          os << " - |";
      }
      os << "\n";
    }
  }
  return os.str();
}

std::string TopkReport::confusion_csv() const {
  std::string csv = "query_stage";
  for (const auto& n : stage_names) csv += ",\"" + n + "\"";
  csv += "\n";
  for (std::size_t s = 0; s < confusion.size(); ++s) {
    csv += "\"" + stage_names[s] + "\"";
    for (auto c : confusion[s]) csv += "," + std::to_string(c);
    csv += "\n";
  }
  return csv;
}

}  // namespace ragruss::eval
