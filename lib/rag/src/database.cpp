#include "ragruss/rag/database.h"

#include <torch/torch.h>

#include <iomanip>
#include <sstream>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"

namespace fs = std::filesystem;

namespace ragruss::rag {

namespace {
at::Tensor normalise(const at::Tensor& x) {
  return torch::nn::functional::normalize(x.to(at::kFloat), torch::nn::functional::NormalizeFuncOptions().dim(1));
}
}  // namespace

ContextDatabase::ContextDatabase(at::Tensor embeddings, std::vector<ContextItem> items) : items_(std::move(items)) {
  RAGRUSS_CHECK(embeddings.dim() == 2 && embeddings.size(0) == static_cast<std::int64_t>(items_.size()),
                "context database: " << embeddings.sizes() << " embeddings for " << items_.size() << " items");
  embeddings_ = normalise(embeddings).contiguous();
}

std::int64_t ContextDatabase::dim() const { return embeddings_.defined() ? embeddings_.size(1) : 0; }

TopK ContextDatabase::search(const at::Tensor& queries, int k, const std::vector<std::string>& exclude_subject) const {
  RAGRUSS_CHECK(size() > 0, "context database is empty");
  RAGRUSS_CHECK(k >= 1 && k <= size(), "k = " << k << " is out of range: the database holds " << size() << " contexts");
  RAGRUSS_CHECK(queries.dim() == 2 && queries.size(1) == dim(),
                "queries have shape " << queries.sizes() << ", the database holds " << dim() << "-d embeddings");
  torch::NoGradGuard no_grad;
  // One query (the closed loop's case): a gemv over contiguous rows, twice as fast as q x E^T, which
  // stays the faster form for batches. Both are bound by reading the N x E floats.
  const at::Tensor qn = normalise(queries);
  at::Tensor scores = qn.size(0) == 1 ? at::mv(embeddings_, qn[0]).unsqueeze(0)
                                      : torch::matmul(qn, embeddings_.t());  // (Q, N)
  if (!exclude_subject.empty()) {
    RAGRUSS_CHECK(static_cast<std::int64_t>(exclude_subject.size()) == queries.size(0), "exclude_subject: one per query");
    auto acc = scores.accessor<float, 2>();
    for (std::int64_t q = 0; q < scores.size(0); ++q) {
      if (exclude_subject[q].empty()) continue;
      for (std::int64_t i = 0; i < size(); ++i)
        if (items_[i].subject == exclude_subject[q]) acc[q][i] = -std::numeric_limits<float>::infinity();
    }
  }
  auto [values, indices] = torch::topk(scores, k, 1, /*largest=*/true, /*sorted=*/true);
  return {indices, values};
}

void ContextDatabase::save(const fs::path& dir) const {
  ensure_output_dir(dir);
  checkpoint::write_safetensors(dir / "embeddings.safetensors", {{"embeddings", embeddings_}},
                                {{"format", kDatabaseFormat}, {"format_version", std::to_string(kDatabaseFormatVersion)}});
  std::string lines;
  for (const auto& it : items_) {
    nlohmann::json j{{"id", it.id},           {"subject", it.subject},       {"frame_first", it.frame_first},
                     {"frame_last", it.frame_last}, {"prev_stage", it.prev_stage}, {"stage", it.stage},
                     {"qa", it.qa}};
    lines += j.dump() + "\n";
  }
  write_file_atomic(dir / "items.jsonl", lines);
  nlohmann::json meta{{"format", kDatabaseFormat},
                      {"format_version", kDatabaseFormatVersion},
                      {"size", size()},
                      {"dim", dim()}};
  write_file_atomic(dir / "database.json", meta.dump(2) + "\n");
}

ContextDatabase ContextDatabase::load(const fs::path& dir) {
  return with_context("loading context database " + dir.string(), [&] {
    nlohmann::json meta;
    try {
      meta = nlohmann::json::parse(read_text_file(dir / "database.json"));
    } catch (const nlohmann::json::exception& e) {
      throw Error("database.json: malformed JSON: " + std::string(e.what()));
    }
    RAGRUSS_CHECK(meta.value("format", "") == kDatabaseFormat && meta.value("format_version", 0) == kDatabaseFormatVersion,
                  "database.json: expected format " << kDatabaseFormat << " v" << kDatabaseFormatVersion);
    auto file = checkpoint::read_safetensors(dir / "embeddings.safetensors");
    RAGRUSS_CHECK(file.tensors.count("embeddings"), "embeddings.safetensors: no tensor \"embeddings\"");
    std::vector<ContextItem> items;
    std::istringstream in(read_text_file(dir / "items.jsonl"));
    int line_no = 0;
    for (std::string line; std::getline(in, line);) {
      ++line_no;
      if (line.empty()) continue;
      try {
        const auto j = nlohmann::json::parse(line);
        ContextItem it;
        it.id = j.at("id").get<std::string>();
        it.subject = j.at("subject").get<std::string>();
        it.frame_first = j.at("frame_first").get<std::string>();
        it.frame_last = j.at("frame_last").get<std::string>();
        it.prev_stage = j.at("prev_stage").get<int>();
        it.stage = j.at("stage").get<int>();
        it.qa = j.value("qa", nlohmann::json::array());
        items.push_back(std::move(it));
      } catch (const nlohmann::json::exception& e) {
        throw Error("items.jsonl: line " + std::to_string(line_no) + ": " + e.what());
      }
    }
    return ContextDatabase(file.tensors.at("embeddings").clone(), std::move(items));
  });
}

TopkReport topk_report(const at::Tensor& query_stages, const at::Tensor& retrieved_stages,
                       const std::vector<std::string>& stage_names, int kmax) {
  const int S = static_cast<int>(stage_names.size());
  RAGRUSS_CHECK(retrieved_stages.dim() == 2 && retrieved_stages.size(1) >= kmax, "topk_report: need (Q, >= kmax) stages");
  TopkReport r;
  r.stage_names = stage_names;
  r.queries_per_stage.assign(S, 0);
  r.hit_rate.assign(kmax, std::vector<double>(S, 0.0));
  r.confusion.assign(S, std::vector<std::int64_t>(S, 0));
  const auto q = query_stages.to(at::kLong).contiguous();
  const auto ret = retrieved_stages.to(at::kLong).contiguous();
  auto qa = q.accessor<std::int64_t, 1>();
  auto ra = ret.accessor<std::int64_t, 2>();
  std::vector<std::vector<std::int64_t>> hits(kmax, std::vector<std::int64_t>(S, 0));
  for (std::int64_t i = 0; i < q.size(0); ++i) {
    const auto s = qa[i];
    RAGRUSS_CHECK(s >= 1 && s <= S, "topk_report: query stage " << s << " out of range");
    r.queries_per_stage[s - 1]++;
    const auto top1 = ra[i][0];
    if (top1 >= 1 && top1 <= S) r.confusion[s - 1][top1 - 1]++;
    bool hit = false;
    for (int k = 0; k < kmax; ++k) {
      hit = hit || ra[i][k] == s;
      if (hit) hits[k][s - 1]++;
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
  return {{"per_stage", per_stage}, {"average", avg}, {"confusion", confusion}, {"stages", stage_names}};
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
  return os.str();
}

}  // namespace ragruss::rag
