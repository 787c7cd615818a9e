#pragma once
// The context database: L2-normalised retriever embeddings of every training entry, plus what each
// context needs later (frame ids, stages, its QA). Exact cosine top-k for batches of queries.
//
// Exact means: the scores are the canonical fp32 cosines (kernel::exact_dot: products and sums in
// double in one fixed order, rounded once) and the ranking is by score descending, then index
// ascending. Every method returns the same indices and the same score bits as scoring every row that
// way and sorting (SearchMethod::kExhaustive, the brute-force reference). The fast methods only prune:
//  - kCompact scans an int8 copy of the rows (about one byte per entry and width, built at
//    construction, never saved), bounds |approx - exact| per row, and re-scores exactly every row
//    whose upper bound reaches the k-th best lower bound, so no row that can be in the top-k (ties at
//    the k-th score included) is skipped;
//  - kProjected does the same from fp32 coordinates in m principal directions of the rows plus a bound
//    on each row's part outside them (4 (m + 1) bytes per row). For nearly low-rank embeddings whose
//    nearest neighbours nearly tie, which the int8 error cannot separate, it rescores far fewer rows;
//  - kDense does the same from an fp32 GEMM (q x E^T through BLAS) with the worst-case rounding bound
//    gamma_E ||q|| ||e|| as the error (for CPUs where the GEMM beats the int8 scan).
// Measured sizes, rescored shares and times: bench/rag (bench_retriever) and experiments/history.md.
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <unordered_map>
#include <vector>

namespace ragruss::rag {

namespace kernel {
struct ProjectedRows;
}

inline constexpr const char* kDatabaseFormat = "ragruss.context_db";
inline constexpr int kDatabaseFormatVersion = 1;

struct ContextItem {
  std::string id;           // dataset A entry id
  std::string source;       // dataset folder of an extra training set; empty = the retriever's own dataset
  std::string subject;      // subject the context comes from
  std::string frame_first;  // frame id of I_t-D
  std::string frame_last;   // frame id of I_t
  int prev_stage = 0;       // 0 = no previous stage
  int stage = 0;            // stage of the last frame, 1-based
  nlohmann::json qa = nlohmann::json::array();  // the context's question/answer turns (filled by dataset C)
};

struct TopK {
  at::Tensor indices;  // (Q, k) int64 into the database
  at::Tensor scores;   // (Q, k) float32 cosine similarity, descending (ties: lower index first)
};

enum class SearchMethod {
  kAuto,        // kProjected when the database chose a projection (see DatabaseOptions), else kCompact
  kCompact,     // int8 scan + exact re-scoring of the rows the error bound cannot rule out
  kDense,       // fp32 GEMM scan + exact re-scoring (the BLAS rounding bound)
  kExhaustive,  // every row scored exactly, then sorted: the reference the others must equal
  kProjected,   // projected scan + exact re-scoring; kCompact when the database has no projection
};

struct DatabaseOptions {
  // Directions of the projected first pass. -1: chosen at construction for databases of at least
  // kCalibrateRows rows: none (int8), 8, 16, 24 or 32 directions, whichever costs least on 16 sample
  // queries (rows spread through the database, each with its own subject excluded), cost = bytes
  // scanned + 100 x width bytes per row scored exactly (the weight fitted on make demo's database,
  // experiments/history.md). Deterministic (counts, not timings). 0: none. m: m directions (a multiple of 8 below the
  // width, at most 2048). Results never depend on it, only speed.
  int projection = -1;
};
inline constexpr std::int64_t kCalibrateRows = 2048;

struct SearchStats {
  std::int64_t queries = 0;
  std::int64_t rescored = 0;  // rows scored exactly, summed over queries
};

class ContextDatabase {
 public:
  ContextDatabase();  // empty
  // embeddings: (N, E) float32 (normalised here); items.size() == N.
  ContextDatabase(at::Tensor embeddings, std::vector<ContextItem> items, DatabaseOptions options = {});

  std::int64_t size() const { return static_cast<std::int64_t>(items_.size()); }
  std::int64_t dim() const;
  const ContextItem& item(std::int64_t i) const { return items_.at(static_cast<std::size_t>(i)); }
  const std::vector<ContextItem>& items() const { return items_; }
  const at::Tensor& embeddings() const { return embeddings_; }

  // queries: (Q, E) float32, finite (normalised here). k in [1, size()], else a clear error.
  // `exclude_subject` (optional, one per query; "" = none) drops contexts of that subject; when fewer
  // than k remain, the excluded ones fill the tail with score -inf in index order.
  // Runs on at::get_num_threads() threads across queries; results do not depend on the thread count.
  TopK search(const at::Tensor& queries, int k, const std::vector<std::string>& exclude_subject = {},
              SearchMethod method = SearchMethod::kAuto, SearchStats* stats = nullptr) const;
  // (ours) The top-k with one context per subject: each eligible subject's best row, the subjects
  // ranked by it (score descending, then index ascending), so the k contexts are k independent
  // examinations rather than neighbouring frames of one. When fewer than k subjects are eligible, the
  // remaining eligible rows follow in rank order, then the excluded ones at -inf as search() fills
  // them. Exact: search()'s ranking, widened until k subjects appear in it or every row is ranked.
  TopK search_distinct_subjects(const at::Tensor& queries, int k, const std::vector<std::string>& exclude_subject = {},
                                SearchMethod method = SearchMethod::kAuto, SearchStats* stats = nullptr) const;
  // The canonical exact scores of every row for each query: (Q, N) float32.
  at::Tensor exact_scores(const at::Tensor& queries) const;
  // Directions of the projected first pass the database chose or was given (0: the int8 scan).
  int projection_directions() const;

  // <dir>/embeddings.safetensors + <dir>/items.jsonl + <dir>/database.json
  void save(const std::filesystem::path& dir) const;
  static ContextDatabase load(const std::filesystem::path& dir, DatabaseOptions options = {});

 private:
  at::Tensor embeddings_;  // (N, E) float32, rows L2-normalised, contiguous
  std::vector<ContextItem> items_;
  // The first-pass copies of embeddings_ (src/search_kernel.h): int8 rows, and projected rows when
  // chosen. Built at construction, never saved, never changed after: copies share them.
  struct Index;
  std::shared_ptr<Index> index_;
  void choose_projection(int option);
  TopK search_with(const at::Tensor& queries, int k, const std::vector<std::string>& exclude_subject,
                   SearchMethod method, SearchStats* stats, const kernel::ProjectedRows& projected) const;
  std::vector<std::int32_t> subject_id_;  // (N) index into subject_index_
  std::unordered_map<std::string, std::int32_t> subject_index_;
};

}  // namespace ragruss::rag
