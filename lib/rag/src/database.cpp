#include "ragruss/rag/database.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <iomanip>
#include <limits>
#include <map>
#include <memory>
#include <queue>
#include <sstream>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "search_kernel.h"

namespace fs = std::filesystem;

namespace ragruss::rag {

namespace {
at::Tensor normalize(const at::Tensor& x) {
  return torch::nn::functional::normalize(x.to(at::kFloat), torch::nn::functional::NormalizeFuncOptions().dim(1));
}

struct Ranked {
  float score;
  std::int64_t index;
};
// The ranking: score descending, then index ascending.
bool before(const Ranked& a, const Ranked& b) { return a.score > b.score || (a.score == b.score && a.index < b.index); }

// One query's top-k from approximate scores approx (N) with |approx[r] - exact(r)| <= bound(r):
//  1. the S = 2k + 6 eligible rows with the largest approx are scored exactly; tau0 = the k-th best
//     of those (no larger than the true k-th score: they are real eligible rows);
//  2. the eligible rows whose upper bound reaches tau0 are the candidates: the 64 with the highest
//     upper bounds are scored first, then the rest in row order, tau = the k-th best exact score so
//     far, each candidate skipped when its upper bound is below tau: it scores strictly less than
//     the k-th exact score, so it cannot be in the top-k, nor tie with it.
// Writes k (index, score) pairs; returns the rows scored exactly. upper: scratch of N floats.
template <class Bound, class Exact, class Eligible>
std::int64_t select_topk(const float* approx, std::int64_t n, int k, Bound bound, Exact exact, Eligible eligible,
                         float* upper, std::int64_t* out_index, float* out_score) {
  for (std::int64_t r = 0; r < n; ++r) upper[r] = approx[r] + bound(r);  // vectorised
  // Blocks of 16 rows are skipped with one vectorised count when none reaches the threshold.
  constexpr std::int64_t kBlock = 16;
  auto any_reach = [](const float* x, std::int64_t r0, std::int64_t r1, float t) {
    int c = 0;
    if (r1 - r0 == kBlock) {
      for (std::int64_t i = 0; i < kBlock; ++i) c += x[r0 + i] >= t;
    } else {
      for (std::int64_t r = r0; r < r1; ++r) c += x[r] >= t;
    }
    return c > 0;
  };
  const std::size_t sample = 2 * static_cast<std::size_t>(k) + 6;
  using Approx = std::pair<float, std::int64_t>;  // (approx, row): the smallest on top
  std::priority_queue<Approx, std::vector<Approx>, std::greater<Approx>> best;
  float cut = -std::numeric_limits<float>::infinity();  // the sample-th largest approx so far
  for (std::int64_t r0 = 0; r0 < n; r0 += kBlock) {
    const std::int64_t r1 = std::min(n, r0 + kBlock);
    if (best.size() == sample && !any_reach(approx, r0, r1, cut)) continue;
    for (std::int64_t r = r0; r < r1; ++r) {
      if (approx[r] <= cut || !eligible(r)) continue;
      best.emplace(approx[r], r);
      if (best.size() > sample) best.pop();
      if (best.size() == sample) cut = best.top().first;
    }
  }
  float tau = -std::numeric_limits<float>::infinity();
  std::int64_t rescored = 0;
  if (best.size() >= static_cast<std::size_t>(k)) {
    std::vector<float> sampled;
    for (; !best.empty(); best.pop()) sampled.push_back(exact(best.top().second));
    rescored += static_cast<std::int64_t>(sampled.size());
    std::nth_element(sampled.begin(), sampled.begin() + (k - 1), sampled.end(), std::greater<float>());
    tau = sampled[static_cast<std::size_t>(k - 1)];
  }
  std::vector<Approx> candidates;  // (upper, row)
  for (std::int64_t r0 = 0; r0 < n; r0 += kBlock) {
    const std::int64_t r1 = std::min(n, r0 + kBlock);
    if (!any_reach(upper, r0, r1, tau)) continue;
    for (std::int64_t r = r0; r < r1; ++r)
      if (upper[r] >= tau && eligible(r)) candidates.emplace_back(upper[r], r);
  }
  std::vector<Ranked> ranked;
  std::priority_queue<float, std::vector<float>, std::greater<float>> kth;  // the k best exact scores
  auto score = [&](std::int64_t r) {
    const float x = exact(r);
    ranked.push_back({x, r});
    kth.push(x);
    if (static_cast<int>(kth.size()) > k) kth.pop();
    if (static_cast<int>(kth.size()) == k) tau = std::max(tau, kth.top());
  };
  // The best kLead candidates by upper bound first (random access, but they raise tau the most), then
  // the rest in row order (sequential memory), each skipped once its upper bound is below tau.
  constexpr std::size_t kLead = 64;
  std::vector<char> done(candidates.size(), 0);
  if (candidates.size() > kLead) {
    std::vector<std::size_t> lead(candidates.size());
    for (std::size_t i = 0; i < lead.size(); ++i) lead[i] = i;
    auto higher = [&](std::size_t x, std::size_t y) {
      return candidates[x].first > candidates[y].first || (candidates[x].first == candidates[y].first && x < y);
    };
    std::partial_sort(lead.begin(), lead.begin() + kLead, lead.end(), higher);
    for (std::size_t i = 0; i < kLead; ++i) {
      const auto [up, r] = candidates[lead[i]];
      if (up < tau) break;  // sorted: every later lead row is below tau too
      score(r);
      done[lead[i]] = 1;
    }
  }
  for (std::size_t i = 0; i < candidates.size(); ++i)
    if (!done[i] && candidates[i].first >= tau) score(candidates[i].second);
  rescored += static_cast<std::int64_t>(ranked.size());
  const auto take = std::min<std::size_t>(static_cast<std::size_t>(k), ranked.size());
  std::partial_sort(ranked.begin(), ranked.begin() + static_cast<std::ptrdiff_t>(take), ranked.end(), before);
  std::size_t filled = 0;
  for (; filled < take; ++filled) {
    out_index[filled] = ranked[filled].index;
    out_score[filled] = ranked[filled].score;
  }
  // Fewer than k eligible rows: the excluded ones follow at -inf, in index order.
  for (std::int64_t r = 0; r < n && filled < static_cast<std::size_t>(k); ++r)
    if (!eligible(r)) {
      out_index[filled] = r;
      out_score[filled++] = -std::numeric_limits<float>::infinity();
    }
  return rescored;
}

// Unit roundoff of fp32 and the worst-case relative error of a dim-term fp32 dot product (any order).
constexpr double kUnitRoundoff = 1.0 / (1 << 24);
double gamma(std::int64_t dim) { return dim * kUnitRoundoff / (1.0 - dim * kUnitRoundoff); }
}  // namespace

struct ContextDatabase::Index {
  kernel::CompactRows compact;      // int8 copy of the embeddings
  kernel::ProjectedRows projected;  // projected copy; m = 0: none
};

ContextDatabase::ContextDatabase() : index_(std::make_shared<Index>()) {}

ContextDatabase::ContextDatabase(at::Tensor embeddings, std::vector<ContextItem> items, DatabaseOptions options)
    : items_(std::move(items)), index_(std::make_shared<Index>()) {
  RAGRUSS_CHECK(embeddings.dim() == 2 && embeddings.size(0) == static_cast<std::int64_t>(items_.size()),
                "context database: " << embeddings.sizes() << " embeddings for " << items_.size() << " items");
  RAGRUSS_CHECK(embeddings.size(1) >= 1 && embeddings.size(1) <= 65536,
                "context database: embedding width " << embeddings.size(1) << " is out of range [1, 65536]");
  torch::NoGradGuard no_grad;
  embeddings_ = normalize(embeddings).contiguous();
  RAGRUSS_CHECK(embeddings_.numel() == 0 || torch::isfinite(embeddings_).all().item<bool>(),
                "context database: embeddings contain NaN or infinity");
  index_->compact = kernel::build_compact(embeddings_.data_ptr<float>(), embeddings_.size(0), embeddings_.size(1));
  subject_id_.reserve(items_.size());
  for (const auto& it : items_)
    subject_id_.push_back(
        subject_index_.emplace(it.subject, static_cast<std::int32_t>(subject_index_.size())).first->second);
  choose_projection(options.projection);
}

void ContextDatabase::choose_projection(int option) {
  const std::int64_t n = size(), d = dim();
  RAGRUSS_CHECK(option >= -1 && (option <= 0 || (option % 8 == 0 && option < d && d <= 2048)),
                "context database: projection = " << option << " (use -1, 0 or a multiple of 8 below the width " << d
                                                  << ", for widths up to 2048)");
  if (option == 0 || n == 0) return;
  if (option > 0) {
    index_->projected =
        kernel::build_projected(embeddings_.data_ptr<float>(), n, d,
                                kernel::principal_basis(embeddings_.data_ptr<float>(), n, d, option), option);
    return;
  }
  if (n < kCalibrateRows || d < 16 || d > 2048) return;
  const float* e = embeddings_.data_ptr<float>();
  const std::int64_t m_max = std::min<std::int64_t>(32, (d - 1) / 8 * 8);
  const auto basis = kernel::principal_basis(e, n, d, m_max);
  constexpr std::int64_t kSample = 16;
  std::vector<std::int64_t> rows;
  std::vector<std::string> exclude;
  for (std::int64_t i = 0; i < kSample; ++i) {
    rows.push_back((2 * i + 1) * n / (2 * kSample));
    exclude.push_back(subject_index_.size() > 1 ? items_[static_cast<std::size_t>(rows.back())].subject : "");
  }
  const at::Tensor queries = embeddings_.index_select(0, torch::tensor(rows));
  auto cost = [&](SearchMethod method, const kernel::ProjectedRows& p, double bytes_per_row) {
    SearchStats stats;
    search_with(queries, 2, exclude, method, &stats, p);
    return bytes_per_row * static_cast<double>(n) +
           100.0 * static_cast<double>(d) * static_cast<double>(stats.rescored) / kSample;
  };
  double best = cost(SearchMethod::kCompact, index_->projected, static_cast<double>(index_->compact.stride + 12));
  std::vector<std::int64_t> ms;
  for (std::int64_t m = 8; m <= m_max; m += 8) ms.push_back(m);
  for (auto& p : kernel::build_projected(e, n, d, basis, ms)) {
    const double c = cost(SearchMethod::kProjected, p, static_cast<double>(4 * p.m + 4));
    if (c < best) {
      best = c;
      index_->projected = std::move(p);
    }
  }
}

int ContextDatabase::projection_directions() const { return static_cast<int>(index_->projected.m); }

std::int64_t ContextDatabase::dim() const { return embeddings_.defined() ? embeddings_.size(1) : 0; }

at::Tensor ContextDatabase::exact_scores(const at::Tensor& queries) const {
  RAGRUSS_CHECK(queries.dim() == 2 && queries.size(1) == dim(),
                "queries have shape " << queries.sizes() << ", the database holds " << dim() << "-d embeddings");
  torch::NoGradGuard no_grad;
  const at::Tensor qn = normalize(queries).contiguous();
  auto out = torch::empty({qn.size(0), size()}, torch::kFloat);
  const auto isa = kernel::best_isa();
  const float* e = embeddings_.data_ptr<float>();
  for (std::int64_t q = 0; q < qn.size(0); ++q) {
    const float* qp = qn.data_ptr<float>() + q * dim();
    float* o = out.data_ptr<float>() + q * size();
    for (std::int64_t r = 0; r < size(); ++r) o[r] = kernel::exact_dot(qp, e + r * dim(), dim(), isa);
  }
  return out;
}

TopK ContextDatabase::search(const at::Tensor& queries, int k, const std::vector<std::string>& exclude_subject,
                             SearchMethod method, SearchStats* stats) const {
  return search_with(queries, k, exclude_subject, method, stats, index_->projected);
}

TopK ContextDatabase::search_distinct_subjects(const at::Tensor& queries, int k,
                                               const std::vector<std::string>& exclude_subject, SearchMethod method,
                                               SearchStats* stats) const {
  RAGRUSS_CHECK(k >= 1 && k <= size(), "k = " << k << " is out of range: the database holds " << size() << " contexts");
  RAGRUSS_CHECK(queries.dim() == 2, "queries have shape " << queries.sizes() << ", expected (Q, " << dim() << ")");
  const std::int64_t nq = queries.size(0), n = size();
  auto indices = torch::empty({nq, k}, torch::kLong);
  auto scores = torch::empty({nq, k}, torch::kFloat);
  std::vector<std::int64_t> pending(static_cast<std::size_t>(nq));
  for (std::int64_t q = 0; q < nq; ++q) pending[static_cast<std::size_t>(q)] = q;
  // A subject's first row in the ranking is its best; k subjects among the first `wide` rows are the
  // k best subjects (any other subject's best scores no higher than the wide-th row).
  std::int64_t wide = std::min<std::int64_t>(n, std::max<std::int64_t>(4 * static_cast<std::int64_t>(k), 16));
  while (!pending.empty()) {
    std::vector<std::string> exclude;
    if (!exclude_subject.empty())
      for (auto q : pending) exclude.push_back(exclude_subject.at(static_cast<std::size_t>(q)));
    const TopK top = search(queries.index_select(0, torch::tensor(pending, torch::kLong)), static_cast<int>(wide),
                            exclude, method, stats);
    const at::Tensor idx = top.indices.contiguous(), sc = top.scores.contiguous();
    std::vector<std::int64_t> unresolved;
    for (std::size_t i = 0; i < pending.size(); ++i) {
      const std::int64_t* ri = idx.data_ptr<std::int64_t>() + static_cast<std::int64_t>(i) * wide;
      const float* rs = sc.data_ptr<float>() + static_cast<std::int64_t>(i) * wide;
      std::vector<std::int64_t> firsts, rest;  // ranks
      std::vector<char> seen(subject_index_.size(), 0);
      bool complete = wide == n;  // every row ranked, or every eligible one (the -inf tail reached)
      for (std::int64_t j = 0; j < wide; ++j) {
        if (!std::isfinite(rs[j])) complete = true;
        char& s = seen[static_cast<std::size_t>(subject_id_[static_cast<std::size_t>(ri[j])])];
        (std::isfinite(rs[j]) && !s ? firsts : rest).push_back(j);
        if (std::isfinite(rs[j])) s = 1;
      }
      if (static_cast<std::int64_t>(firsts.size()) < k && !complete) {
        unresolved.push_back(pending[i]);
        continue;
      }
      firsts.insert(firsts.end(), rest.begin(), rest.end());  // rest keeps rank order: eligible, then -inf
      std::int64_t* oi = indices.data_ptr<std::int64_t>() + pending[i] * k;
      float* os = scores.data_ptr<float>() + pending[i] * k;
      for (int j = 0; j < k; ++j) {
        oi[j] = ri[firsts[static_cast<std::size_t>(j)]];
        os[j] = rs[firsts[static_cast<std::size_t>(j)]];
      }
    }
    pending = std::move(unresolved);
    wide = std::min(n, 4 * wide);
  }
  return {indices, scores};
}

TopK ContextDatabase::search_with(const at::Tensor& queries, int k, const std::vector<std::string>& exclude_subject,
                                  SearchMethod method, SearchStats* stats,
                                  const kernel::ProjectedRows& projected) const {
  RAGRUSS_CHECK(size() > 0, "context database is empty");
  RAGRUSS_CHECK(k >= 1 && k <= size(), "k = " << k << " is out of range: the database holds " << size() << " contexts");
  RAGRUSS_CHECK(queries.dim() == 2 && queries.size(1) == dim(),
                "queries have shape " << queries.sizes() << ", the database holds " << dim() << "-d embeddings");
  RAGRUSS_CHECK(
      exclude_subject.empty() || static_cast<std::int64_t>(exclude_subject.size()) == queries.size(0),
      "exclude_subject: one per query (" << exclude_subject.size() << " for " << queries.size(0) << " queries)");
  torch::NoGradGuard no_grad;
  const at::Tensor qn = normalize(queries).contiguous();  // (Q, E) float32
  {
    const float* p = qn.data_ptr<float>();
    bool finite = true;
    for (std::int64_t i = 0; i < qn.numel(); ++i) finite = finite && std::isfinite(p[i]);
    RAGRUSS_CHECK(finite, "queries contain NaN or infinity");
  }
  const std::int64_t nq = qn.size(0), n = size(), d = dim();
  if (method == SearchMethod::kAuto || method == SearchMethod::kProjected)
    method = projected.m > 0 ? SearchMethod::kProjected : SearchMethod::kCompact;
  // Excluded subject per query as an id (-1: none, or a subject the database does not hold).
  std::vector<std::int32_t> excluded(static_cast<std::size_t>(nq), -1);
  for (std::size_t q = 0; q < exclude_subject.size(); ++q)
    if (auto it = subject_index_.find(exclude_subject[q]); !exclude_subject[q].empty() && it != subject_index_.end())
      excluded[q] = it->second;

  at::Tensor dense;  // (Q, N) fp32 BLAS scores for kDense
  if (method == SearchMethod::kDense) dense = torch::matmul(qn, embeddings_.t()).contiguous();
  auto indices = torch::empty({nq, k}, torch::kLong);
  auto scores = torch::empty({nq, k}, torch::kFloat);
  std::vector<std::int64_t> rescored(static_cast<std::size_t>(nq), 0);
  const auto isa = kernel::best_isa();
  const float* e = embeddings_.data_ptr<float>();
  const double gamma_d = gamma(d);

  at::parallel_for(0, nq, 1, [&](std::int64_t q0, std::int64_t q1) {
    const std::unique_ptr<float[]> scratch(new float[static_cast<std::size_t>(2 * n)]);  // uninitialised
    float* approx = scratch.get();
    float* upper = approx + n;
    for (std::int64_t q = q0; q < q1; ++q) {
      const float* qp = qn.data_ptr<float>() + q * d;
      const std::int32_t ex = excluded[static_cast<std::size_t>(q)];
      auto eligible = [&](std::int64_t r) { return ex < 0 || subject_id_[static_cast<std::size_t>(r)] != ex; };
      auto exact = [&](std::int64_t r) { return kernel::exact_dot(qp, e + r * d, d, isa); };
      std::int64_t* oi = indices.data_ptr<std::int64_t>() + q * k;
      float* os = scores.data_ptr<float>() + q * k;
      auto& count = rescored[static_cast<std::size_t>(q)];
      if (method == SearchMethod::kCompact) {
        const auto cq = kernel::quantize_query(qp, d, index_->compact.stride);
        kernel::approx_scores(index_->compact, cq, approx, isa);
        const float slack = kernel::rounding_slack(index_->compact, cq);
        const float* err = index_->compact.err_norm.data();
        const float* code = index_->compact.code_norm.data();
        const float qnorm = cq.norm, qerr = cq.err_norm;  // by value: no aliasing with the scratch
        count = select_topk(
            approx, n, k, [=](std::int64_t r) { return qnorm * err[r] + qerr * code[r] + slack; }, exact, eligible,
            upper, oi, os);
      } else if (method == SearchMethod::kProjected) {
        const auto pq = kernel::project_query(projected, qp);
        kernel::projected_scores(projected, pq, approx, isa);
        const float* res = projected.resid.data();
        const float qres = pq.resid, c = pq.bound_const;
        count = select_topk(
            approx, n, k, [=](std::int64_t r) { return qres * res[r] + c; }, exact, eligible, upper, oi, os);
      } else if (method == SearchMethod::kDense) {
        // |fl(q . e) - q . e| <= gamma_E sum |q_j e_j| <= gamma_E ||q|| ||e||, plus the rounding slack.
        double qnorm2 = 0.0;
        for (std::int64_t j = 0; j < d; ++j) qnorm2 += static_cast<double>(qp[j]) * qp[j];
        const double qnorm = std::sqrt(qnorm2) * (1.0 + 1e-12);
        const auto b = static_cast<float>(gamma_d * qnorm * index_->compact.max_row_norm * 1.0001 +
                                          1e-6 * (1.0 + 4.0 * qnorm * index_->compact.max_row_norm));
        count = select_topk(
            dense.data_ptr<float>() + q * n, n, k, [&](std::int64_t) { return b; }, exact, eligible, upper, oi, os);
      } else {  // kExhaustive: approx = exact with a zero bound, so every row is scored once.
        for (std::int64_t r = 0; r < n; ++r) approx[r] = exact(r);
        count = select_topk(
            approx, n, k, [](std::int64_t) { return 0.0f; }, [&](std::int64_t r) { return approx[r]; }, eligible, upper,
            oi, os);
        count = n;
      }
    }
  });
  if (stats) {
    stats->queries += nq;
    for (auto c : rescored) stats->rescored += c;
  }
  return {indices, scores};
}

void ContextDatabase::save(const fs::path& dir) const {
  ensure_output_dir(dir);
  checkpoint::write_safetensors(
      dir / "embeddings.safetensors", {{"embeddings", embeddings_}},
      {{"format", kDatabaseFormat}, {"format_version", std::to_string(kDatabaseFormatVersion)}});
  std::string lines;
  for (const auto& it : items_) {
    nlohmann::json j{{"id", it.id},
                     {"subject", it.subject},
                     {"frame_first", it.frame_first},
                     {"frame_last", it.frame_last},
                     {"prev_stage", it.prev_stage},
                     {"stage", it.stage},
                     {"qa", it.qa}};
    if (!it.source.empty()) j["source"] = it.source;
    lines += j.dump() + "\n";
  }
  write_file_atomic(dir / "items.jsonl", lines);
  nlohmann::json meta{
      {"format", kDatabaseFormat}, {"format_version", kDatabaseFormatVersion}, {"size", size()}, {"dim", dim()}};
  write_file_atomic(dir / "database.json", meta.dump(2) + "\n");
}

ContextDatabase ContextDatabase::load(const fs::path& dir, DatabaseOptions options) {
  return with_context("loading context database " + dir.string(), [&] {
    nlohmann::json meta;
    try {
      meta = nlohmann::json::parse(read_text_file(dir / "database.json"));
    } catch (const nlohmann::json::exception& e) {
      throw Error("database.json: malformed JSON: " + std::string(e.what()));
    }
    RAGRUSS_CHECK(
        meta.value("format", "") == kDatabaseFormat && meta.value("format_version", 0) == kDatabaseFormatVersion,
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
        it.source = j.value("source", std::string());
        items.push_back(std::move(it));
      } catch (const nlohmann::json::exception& e) {
        throw Error("items.jsonl: line " + std::to_string(line_no) + ": " + e.what());
      }
    }
    return ContextDatabase(file.tensors.at("embeddings").clone(), std::move(items), options);
  });
}

}  // namespace ragruss::rag
