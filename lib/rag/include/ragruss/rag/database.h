#pragma once
// The context database: L2-normalised retriever embeddings of every training entry, plus what each
// context needs later (frame ids, stages, its QA). Exact cosine top-k for batches of queries.
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace ragruss::rag {

inline constexpr const char* kDatabaseFormat = "ragruss.context_db";
inline constexpr int kDatabaseFormatVersion = 1;

struct ContextItem {
  std::string id;            // dataset A entry id
  std::string subject;       // subject the context comes from
  std::string frame_first;   // frame id of I_t-D
  std::string frame_last;    // frame id of I_t
  int prev_stage = 0;        // 0 = no previous stage
  int stage = 0;             // stage of the last frame, 1-based
  nlohmann::json qa = nlohmann::json::array();  // the context's question/answer turns (filled by dataset C)
};

struct TopK {
  at::Tensor indices;  // (Q, k) int64 into the database
  at::Tensor scores;   // (Q, k) float32 cosine similarity, descending
};

class ContextDatabase {
 public:
  ContextDatabase() = default;
  // embeddings: (N, E) float32 (normalised here); items.size() == N.
  ContextDatabase(at::Tensor embeddings, std::vector<ContextItem> items);

  std::int64_t size() const { return static_cast<std::int64_t>(items_.size()); }
  std::int64_t dim() const;
  const ContextItem& item(std::int64_t i) const { return items_.at(static_cast<std::size_t>(i)); }
  const std::vector<ContextItem>& items() const { return items_; }
  const at::Tensor& embeddings() const { return embeddings_; }

  // queries: (Q, E) float32 (normalised here). k in [1, size()], else a clear error.
  // `exclude_subject` (optional, one per query) drops contexts of that subject.
  TopK search(const at::Tensor& queries, int k, const std::vector<std::string>& exclude_subject = {}) const;

  // <dir>/embeddings.safetensors + <dir>/items.jsonl + <dir>/database.json
  void save(const std::filesystem::path& dir) const;
  static ContextDatabase load(const std::filesystem::path& dir);

 private:
  at::Tensor embeddings_;
  std::vector<ContextItem> items_;
};

// Retrieval quality as the paper reports it: relevant = same stage; Top@k = share of queries with a
// relevant context among the first k; per stage and the average over stages.
struct TopkReport {
  std::vector<std::string> stage_names;            // index s - 1
  std::vector<std::int64_t> queries_per_stage;
  std::vector<std::vector<double>> hit_rate;       // [k - 1][s - 1], fraction in [0, 1]
  std::vector<double> average;                     // [k - 1], mean over stages with queries
  std::vector<std::vector<std::int64_t>> confusion;  // [true s - 1][top-1 retrieved s - 1]
  nlohmann::json to_json() const;                  // {"per_stage": {...}, "average": {...}, "confusion": ...}
  std::string to_markdown(const std::string& title) const;
};

// query_stages: (Q) int64; retrieved_stages: (Q, kmax) int64 (1-based stages).
TopkReport topk_report(const at::Tensor& query_stages, const at::Tensor& retrieved_stages,
                       const std::vector<std::string>& stage_names, int kmax);

}  // namespace ragruss::rag
