// ContextDatabase::search is exact: every method returns the indices and score bits of the brute-force
// reference (every row scored with kernel::exact_dot, sorted by score descending then index ascending),
// on random and adversarial data. Plus the kernels themselves: AVX2 == scalar bit for bit, the exact dot
// is within an ulp of a long-double dot, and the int8 and projection error bounds hold.
#include "ragruss/rag/database.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <set>

#include "ragruss/core/error.h"
#include "search_kernel.h"  // lib/rag/src: the kernels are internal
#include "support/test_support.h"

namespace ragruss::rag {
namespace {

using kernel::Isa;

std::vector<ContextItem> items_with_subjects(std::int64_t n, int subjects) {
  std::vector<ContextItem> items(static_cast<std::size_t>(n));
  for (std::int64_t i = 0; i < n; ++i) {
    items[i].id = "e" + std::to_string(i);
    items[i].subject = "s" + std::to_string(i % subjects);
  }
  return items;
}

// The reference, written independently of the search: exact scores of all rows (scalar kernel), a full
// sort, excluded rows at -inf after every eligible one, in index order.
TopK brute_force(const ContextDatabase& db, const at::Tensor& queries, int k,
                 const std::vector<std::string>& exclude = {}) {
  const auto qn =
      torch::nn::functional::normalize(queries.to(torch::kFloat), torch::nn::functional::NormalizeFuncOptions().dim(1))
          .contiguous();
  const auto& e = db.embeddings();
  const std::int64_t n = db.size(), d = db.dim(), nq = qn.size(0);
  auto idx = torch::empty({nq, k}, torch::kLong);
  auto sc = torch::empty({nq, k}, torch::kFloat);
  for (std::int64_t q = 0; q < nq; ++q) {
    std::vector<std::tuple<int, float, std::int64_t>> all;  // (excluded, score, index)
    for (std::int64_t r = 0; r < n; ++r) {
      const bool ex = !exclude.empty() && !exclude[q].empty() && db.item(r).subject == exclude[q];
      const float s = kernel::exact_dot(qn.data_ptr<float>() + q * d, e.data_ptr<float>() + r * d, d, Isa::kScalar);
      all.emplace_back(ex, ex ? -std::numeric_limits<float>::infinity() : s, r);
    }
    std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) {
      if (std::get<0>(a) != std::get<0>(b)) return std::get<0>(a) < std::get<0>(b);
      if (std::get<1>(a) != std::get<1>(b)) return std::get<1>(a) > std::get<1>(b);
      return std::get<2>(a) < std::get<2>(b);
    });
    for (int j = 0; j < k; ++j) {
      idx[q][j] = std::get<2>(all[j]);
      sc[q][j] = std::get<1>(all[j]);
    }
  }
  return {idx, sc};
}

bool same_bits(const at::Tensor& a, const at::Tensor& b) {
  return a.sizes() == b.sizes() && a.scalar_type() == b.scalar_type() &&
         std::memcmp(a.contiguous().data_ptr(), b.contiguous().data_ptr(), a.numel() * a.element_size()) == 0;
}

// Every method equals the brute force, bit for bit; returns the rows kAuto rescored per query.
double expect_exact(const ContextDatabase& db, const at::Tensor& queries, int k,
                    const std::vector<std::string>& exclude = {}, const std::string& what = "") {
  SCOPED_TRACE(what + " k=" + std::to_string(k) + " N=" + std::to_string(db.size()) + " E=" + std::to_string(db.dim()));
  const auto ref = brute_force(db, queries, k, exclude);
  SearchStats stats;
  for (auto m : {SearchMethod::kAuto, SearchMethod::kCompact, SearchMethod::kProjected, SearchMethod::kDense,
                 SearchMethod::kExhaustive}) {
    const auto top = db.search(queries, k, exclude, m, m == SearchMethod::kAuto ? &stats : nullptr);
    SCOPED_TRACE("method " + std::to_string(static_cast<int>(m)));
    EXPECT_TRUE(torch::equal(top.indices, ref.indices)) << top.indices.narrow(1, 0, std::min(k, 8)) << "\nvs\n"
                                                        << ref.indices.narrow(1, 0, std::min(k, 8));
    EXPECT_TRUE(same_bits(top.scores, ref.scores));
  }
  return static_cast<double>(stats.rescored) / static_cast<double>(std::max<std::int64_t>(1, stats.queries));
}

TEST(SearchKernel, ExactDotIsTheSameOnAvx2AndScalarAndWithinAnUlp) {
  torch::manual_seed(3);
  for (std::int64_t d : {1, 3, 15, 16, 17, 31, 255, 256, 257, 1000}) {
    const auto a = torch::randn({d}), b = torch::randn({d}) * 1e-3;
    const float* pa = a.data_ptr<float>();
    const float* pb = b.data_ptr<float>();
    const float s = kernel::exact_dot(pa, pb, d, Isa::kScalar);
    EXPECT_EQ(s, kernel::exact_dot(pa, pb, d, kernel::best_isa())) << "dim " << d;
    long double ref = 0;
    for (std::int64_t j = 0; j < d; ++j) ref += static_cast<long double>(pa[j]) * pb[j];
    EXPECT_LE(std::fabs(static_cast<long double>(s) - ref), std::fabs(ref) * 6e-8L + 1e-30L) << "dim " << d;
  }
}

TEST(SearchKernel, ApproxScoresAreTheSameOnAvx2AndScalarAndTheBoundHolds) {
  torch::manual_seed(4);
  for (std::int64_t d : {5, 32, 33, 100, 256}) {
    for (std::int64_t n : {1, 3, 4, 7, 501}) {
      auto rows = torch::randn({n, d});
      rows.narrow(1, 0, 1).mul_(40);  // a spiky coordinate: coarse codes for the rest
      rows = torch::nn::functional::normalize(rows, torch::nn::functional::NormalizeFuncOptions().dim(1)).contiguous();
      const auto c = kernel::build_compact(rows.data_ptr<float>(), n, d);
      for (int t = 0; t < 4; ++t) {
        auto q = t == 0 ? rows[0].clone() : torch::randn({d});
        q = (q / q.norm()).contiguous();
        const auto cq = kernel::quantize_query(q.data_ptr<float>(), d, c.stride);
        std::vector<float> a(static_cast<std::size_t>(n)), b(static_cast<std::size_t>(n));
        kernel::approx_scores(c, cq, a.data(), Isa::kScalar);
        kernel::approx_scores(c, cq, b.data(), kernel::best_isa());
        EXPECT_EQ(0, std::memcmp(a.data(), b.data(), a.size() * sizeof(float))) << "n " << n << " d " << d;
        const float slack = kernel::rounding_slack(c, cq);
        for (std::int64_t r = 0; r < n; ++r) {
          const float exact = kernel::exact_dot(q.data_ptr<float>(), rows.data_ptr<float>() + r * d, d, Isa::kScalar);
          EXPECT_LE(std::fabs(a[r] - exact), kernel::approx_error_bound(c, cq, r, slack)) << "row " << r;
        }
      }
    }
  }
}

// Rows near a low-dimensional subspace, as trained embeddings are: `clusters` centres in a `rank`-d
// subspace of R^d, each row a centre plus in-subspace spread plus full-width noise of `noise`.
at::Tensor low_rank_rows(std::int64_t n, std::int64_t d, std::int64_t rank, int clusters, double noise) {
  const auto basis = torch::randn({rank, d});
  const auto centers = torch::randn({clusters, rank});
  auto coords = centers.index_select(0, torch::arange(n) % clusters) + 0.05 * torch::randn({n, rank});
  auto rows = coords.matmul(basis) + noise * torch::randn({n, d});
  return torch::nn::functional::normalize(rows, torch::nn::functional::NormalizeFuncOptions().dim(1)).contiguous();
}

TEST(SearchKernel, ProjectedScoresAreTheSameOnAvx2AndScalarAndTheBoundHolds) {
  torch::manual_seed(14);
  for (std::int64_t d : {16, 64, 256}) {
    for (std::int64_t n : {1, 7, 8, 9, 501}) {
      for (bool low_rank : {true, false}) {
        const auto rows = low_rank ? low_rank_rows(n, d, 6, 4, 1e-3)
                                   : torch::nn::functional::normalize(
                                         torch::randn({n, d}), torch::nn::functional::NormalizeFuncOptions().dim(1))
                                         .contiguous();
        const auto basis = kernel::principal_basis(rows.data_ptr<float>(), n, d, 8);
        const auto p = kernel::build_projected(rows.data_ptr<float>(), n, d, basis, 8);
        EXPECT_LT(p.gram_err, 1e-9);
        for (int t = 0; t < 4; ++t) {
          auto q = t == 0 ? rows[0].clone() : t == 1 ? -rows[n - 1] + 1e-4 * torch::randn({d}) : torch::randn({d});
          q = (q / q.norm()).contiguous();
          const auto pq = kernel::project_query(p, q.data_ptr<float>());
          std::vector<float> a(static_cast<std::size_t>(n)), b(static_cast<std::size_t>(n));
          kernel::projected_scores(p, pq, a.data(), Isa::kScalar);
          kernel::projected_scores(p, pq, b.data(), kernel::best_isa());
          EXPECT_EQ(0, std::memcmp(a.data(), b.data(), a.size() * sizeof(float))) << "n " << n << " d " << d;
          for (std::int64_t r = 0; r < n; ++r) {
            const float exact = kernel::exact_dot(q.data_ptr<float>(), rows.data_ptr<float>() + r * d, d, Isa::kScalar);
            const float bound = pq.resid * p.resid[static_cast<std::size_t>(r)] + pq.bound_const;
            EXPECT_LE(std::fabs(a[r] - exact), bound) << "row " << r << " d " << d << " low rank " << low_rank;
            if (low_rank && t == 0) EXPECT_LT(bound, 1e-4f) << "a row against its own subspace: a tight bound";
          }
        }
      }
    }
  }
  // A basis that is not orthonormal is refused, and bad m is a clear error.
  const auto rows = torch::randn({10, 16}).contiguous();
  std::vector<double> skew(8 * 16, 0.0);
  for (int i = 0; i < 8; ++i) skew[static_cast<std::size_t>(i * 16 + i)] = 1.001;
  EXPECT_THROW(kernel::build_projected(rows.data_ptr<float>(), 10, 16, skew, 8), Error);
  EXPECT_THROW(kernel::build_projected(rows.data_ptr<float>(), 10, 16, skew, 12), Error);
}

TEST(ContextDatabaseSearch, LowRankDataChoosesTheProjectionAndEqualsBruteForce) {
  torch::manual_seed(15);
  const std::int64_t n = 3001, d = 64;  // above kCalibrateRows: the database chooses its first pass
  const auto rows = low_rank_rows(n, d, 6, 8, 1e-3);
  ContextDatabase db(rows, items_with_subjects(n, 9));
  EXPECT_GT(db.projection_directions(), 0) << "near-ties in a low-rank database: the projection beats int8";
  std::vector<at::Tensor> qs = {rows[17] + 1e-5 * torch::randn({d}), rows[2000].clone(), -rows[5], torch::randn({d})};
  const auto q = torch::stack(qs);
  const std::vector<std::string> ex = {"s8", "s2", "", "s0"};
  SearchStats compact;
  db.search(q, 2, ex, SearchMethod::kCompact, &compact);
  for (int k : {1, 2, 7, 64}) {
    const double rescored = expect_exact(db, q, k, ex, "low rank");
    if (k == 2) EXPECT_LT(rescored, static_cast<double>(compact.rescored) / compact.queries);
    expect_exact(db, q.narrow(0, 1, 1), k, {}, "low rank, query = a row");
  }
  // Random rows: the int8 pass stays (no projection is tight there); forced, the projection is still exact.
  ContextDatabase random(torch::randn({kCalibrateRows, d}), items_with_subjects(kCalibrateRows, 3));
  EXPECT_EQ(random.projection_directions(), 0);
  DatabaseOptions forced;
  forced.projection = 16;
  ContextDatabase small(rows.narrow(0, 0, 300), items_with_subjects(300, 4), forced);
  EXPECT_EQ(small.projection_directions(), 16);
  expect_exact(small, q, 5, ex, "forced projection");
  ContextDatabase forced_random(torch::randn({300, d}), items_with_subjects(300, 4), forced);
  expect_exact(forced_random, q, 5, ex, "forced projection, random rows");
  for (int bad : {-2, 12, 64, 72}) {
    DatabaseOptions o;
    o.projection = bad;
    EXPECT_THROW(ContextDatabase(rows.narrow(0, 0, 50), items_with_subjects(50, 2), o), Error) << bad;
  }
}

TEST(ContextDatabaseSearch, RandomDataEqualsBruteForce) {
  torch::manual_seed(5);
  for (auto [n, d] : std::vector<std::pair<std::int64_t, std::int64_t>>{{1003, 256}, {257, 19}, {64, 33}, {5, 256}}) {
    ContextDatabase db(torch::randn({n, d}), items_with_subjects(n, 7));
    const auto q = torch::randn({20, d});
    for (int k : {1, 2, 5, 64}) {
      if (k > n) continue;
      expect_exact(db, q, k, {}, "random");
      expect_exact(db, q.narrow(0, 0, 1), k, {}, "random single");
    }
    expect_exact(db, q.narrow(0, 0, 3), static_cast<int>(n), {}, "k = N");
  }
}

TEST(ContextDatabaseSearch, NearTiesAndDuplicatesEqualBruteForce) {
  torch::manual_seed(6);
  const std::int64_t d = 256;
  // 4 centres; every row a centre plus noise of 1e-7 .. 1e-3 (near-ties far below the int8 error),
  // and exact duplicates of some rows scattered through the database (ties: lower index first).
  const auto centers = torch::randn({4, d});
  std::vector<at::Tensor> rows;
  for (int i = 0; i < 997; ++i) {
    const double noise = std::pow(10.0, -7.0 + 4.0 * (i % 5) / 4.0);
    rows.push_back(centers[i % 4] + noise * torch::randn({d}));
  }
  for (int i = 0; i < 60; ++i) rows.push_back(rows[static_cast<std::size_t>(i * 7 % 997)].clone());
  const auto emb = torch::stack(rows);
  const std::int64_t n = emb.size(0);
  ContextDatabase db(emb, items_with_subjects(n, 5));
  std::vector<at::Tensor> qs = {
      centers[0].clone(), centers[1] + 1e-6 * torch::randn({d}), -centers[2], emb[13].clone(), emb[7 * 5 % 997].clone(),
      torch::randn({d})};
  const auto q = torch::stack(qs);
  for (int k : {1, 2, 3, 16, 64}) {
    const double rescored = expect_exact(db, q, k, {}, "near ties");
    EXPECT_LE(rescored, static_cast<double>(n));
    expect_exact(db, q.narrow(0, 3, 1), k, {}, "query = a row");
  }
  // Zero rows and a zero query: every score 0, so the order is the index order.
  auto with_zero = emb.clone();
  with_zero[5].zero_();
  with_zero[900].zero_();
  ContextDatabase dz(with_zero, items_with_subjects(n, 5));
  expect_exact(dz, torch::zeros({1, d}), 64, {}, "zero query");
  expect_exact(dz, q, 8, {}, "zero rows");
}

TEST(ContextDatabaseSearch, SubjectExclusionEqualsBruteForce) {
  torch::manual_seed(7);
  const std::int64_t n = 301, d = 64;
  ContextDatabase db(torch::randn({n, d}), items_with_subjects(n, 3));
  const auto q = torch::randn({4, d});
  const std::vector<std::string> ex = {"s1", "", "s0", "no-such-subject"};
  for (int k : {1, 2, 64, 200, static_cast<int>(n)})  // 200, N: more than the eligible rows
    expect_exact(db, q, k, ex, "exclusion");
  const auto top = db.search(q, 250, ex);
  for (int j = 0; j < 250; ++j)
    if (db.item(top.indices[0][j].item<std::int64_t>()).subject == "s1")
      EXPECT_EQ(top.scores[0][j].item<float>(), -std::numeric_limits<float>::infinity());
  EXPECT_THROW(db.search(q, 2, {"s1"}), Error);
}

// The one-per-subject reference: the brute-force ranking of every row, each subject's first eligible
// row in rank order, then the other rows in rank order (eligible ones, then the excluded at -inf).
TopK brute_force_distinct(const ContextDatabase& db, const at::Tensor& queries, int k,
                          const std::vector<std::string>& exclude) {
  const auto all = brute_force(db, queries, static_cast<int>(db.size()), exclude);
  auto idx = torch::empty({queries.size(0), k}, torch::kLong);
  auto sc = torch::empty({queries.size(0), k}, torch::kFloat);
  for (std::int64_t q = 0; q < queries.size(0); ++q) {
    std::vector<std::int64_t> order, rest;
    std::set<std::string> seen;
    for (std::int64_t j = 0; j < db.size(); ++j) {
      const bool eligible = std::isfinite(all.scores[q][j].item<float>());
      const auto& subject = db.item(all.indices[q][j].item<std::int64_t>()).subject;
      (eligible && seen.insert(subject).second ? order : rest).push_back(j);
    }
    order.insert(order.end(), rest.begin(), rest.end());
    for (int j = 0; j < k; ++j) {
      idx[q][j] = all.indices[q][order[static_cast<std::size_t>(j)]];
      sc[q][j] = all.scores[q][order[static_cast<std::size_t>(j)]];
    }
  }
  return {idx, sc};
}

TEST(ContextDatabaseSearch, DistinctSubjectsEqualBruteForce) {
  torch::manual_seed(8);
  const std::int64_t d = 32;
  // Clustered rows (each subject's rows near one another, as neighbouring frames of one examination
  // are), so a subject's rows crowd the plain top-k and the search must widen; and random rows.
  const auto centers = torch::randn({9, d});
  std::vector<at::Tensor> rows;
  for (int i = 0; i < 450; ++i) rows.push_back(centers[i % 9] + 0.05 * torch::randn({d}));
  const auto clustered = torch::stack(rows);
  for (const auto& emb : {clustered, torch::randn({450, d})}) {
    ContextDatabase db(emb, items_with_subjects(450, 9));
    const auto q = torch::cat({centers.narrow(0, 0, 3), torch::randn({3, d})});
    const std::vector<std::string> ex = {"s0", "", "s2", "s4", "", "no-such-subject"};
    for (int k : {1, 2, 8, 9, 12, 450}) {  // 9: every subject; 12, 450: fewer subjects than k
      SCOPED_TRACE("k=" + std::to_string(k));
      for (const auto& exclude : {std::vector<std::string>{}, ex}) {
        const auto ref = brute_force_distinct(db, q, k, exclude);
        for (auto m : {SearchMethod::kAuto, SearchMethod::kExhaustive}) {
          const auto top = db.search_distinct_subjects(q, k, exclude, m);
          EXPECT_TRUE(torch::equal(top.indices, ref.indices)) << top.indices << "\nvs\n" << ref.indices;
          EXPECT_TRUE(same_bits(top.scores, ref.scores));
        }
      }
    }
    // Where 8 subjects are eligible, the first 8 contexts come from 8 subjects.
    const auto top = db.search_distinct_subjects(q, 8, ex);
    for (std::int64_t i = 0; i < q.size(0); ++i) {
      std::set<std::string> subjects;
      for (int j = 0; j < 8; ++j) subjects.insert(db.item(top.indices[i][j].item<std::int64_t>()).subject);
      EXPECT_EQ(subjects.size(), 8u);
    }
    // The top-1 is search()'s.
    EXPECT_TRUE(torch::equal(db.search_distinct_subjects(q, 1, ex).indices, db.search(q, 1, ex).indices));
  }
  ContextDatabase db(torch::randn({20, d}), items_with_subjects(20, 2));
  EXPECT_THROW(db.search_distinct_subjects(torch::randn({1, d}), 21), Error);
  EXPECT_THROW(db.search_distinct_subjects(torch::randn({1, d + 1}), 2), Error);
}

TEST(ContextDatabaseSearch, DefaultSizeMatchesTheBlasGemvAndDoesNotDependOnThreads) {
  // The default database size (13,608 x 256). The old path (BLAS gemv + torch::topk) rounds differently
  // (by a few 1e-8) and breaks ties arbitrarily; without near-ties it ranks the same.
  torch::manual_seed(8);
  const std::int64_t n = 13608, d = 256;
  ContextDatabase db(torch::randn({n, d}), items_with_subjects(n, 11));
  const auto q = torch::randn({8, d});
  const double rescored = expect_exact(db, q, 2, {}, "default size");
  EXPECT_LT(rescored, 200.0);                // the int8 bound leaves few rows to rescore on random data
  EXPECT_EQ(db.projection_directions(), 0);  // random rows: no projection is chosen
  const auto qn = torch::nn::functional::normalize(q, torch::nn::functional::NormalizeFuncOptions().dim(1));
  const auto top = db.search(q, 2);
  for (int i = 0; i < 8; ++i) {
    auto [v, idx] = torch::topk(at::mv(db.embeddings(), qn[i]), 2);
    EXPECT_TRUE(torch::equal(idx, top.indices[i]));
    EXPECT_LT((v - top.scores[i]).abs().max().item<float>(), 1e-6f);
  }
  const int threads = at::get_num_threads();
  const auto q8 = torch::randn({8, d});
  at::set_num_threads(2);
  const auto two = db.search(q8, 5);
  at::set_num_threads(1);
  const auto one = db.search(q8, 5);
  EXPECT_TRUE(same_bits(one.scores, two.scores));
  EXPECT_TRUE(torch::equal(one.indices, two.indices));
  at::set_num_threads(threads);
}

TEST(ContextDatabaseSearch, BadInputIsAClearErrorAndLoadRebuildsTheCompactCopy) {
  torch::manual_seed(9);
  ContextDatabase db(torch::randn({50, 16}), items_with_subjects(50, 2));
  auto bad = torch::randn({1, 16});
  bad[0][3] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(db.search(bad, 1), Error);
  EXPECT_THROW(db.search(torch::randn({1, 16}), 0), Error);
  EXPECT_THROW(db.search(torch::randn({1, 16}), 51), Error);
  auto emb = torch::randn({3, 4});
  emb[1][1] = std::numeric_limits<float>::infinity();
  EXPECT_THROW(ContextDatabase(emb, items_with_subjects(3, 1)), Error);
  test::TempDir dir;
  db.save(dir.path());
  const auto back = ContextDatabase::load(dir.path());
  EXPECT_EQ(back.size(), 50);  // its int8 copy is rebuilt: expect_exact below searches with it
  const auto q = torch::randn({3, 16});
  // load normalises again (a last-bit change of some rows), so: exact against its own rows, same ranking.
  expect_exact(back, q, 4, {}, "loaded");
  EXPECT_TRUE(torch::equal(back.search(q, 4).indices, db.search(q, 4).indices));
}

TEST(ContextDatabase, TopKMatchesBruteForceAndRoundTrips) {
  torch::manual_seed(1);
  const auto emb = torch::randn({200, 16});
  std::vector<ContextItem> items(200);
  for (int i = 0; i < 200; ++i) {
    items[i].id = "e" + std::to_string(i);
    items[i].subject = "s" + std::to_string(i % 7);
    items[i].stage = 1 + i % 8;
  }
  ContextDatabase db(emb, items);
  const auto q = torch::randn({10, 16});
  const auto top = db.search(q, 3);
  const auto en = emb / emb.norm(2, 1, true);
  const auto qn = q / q.norm(2, 1, true);
  for (int i = 0; i < 10; ++i) {
    std::vector<std::pair<float, int>> all;
    for (int j = 0; j < 200; ++j) all.push_back({(qn[i] * en[j]).sum().item<float>(), j});
    std::sort(all.begin(), all.end(), [](auto a, auto b) { return a.first > b.first; });
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(top.indices[i][k].item<std::int64_t>(), all[k].second);
      EXPECT_NEAR(top.scores[i][k].item<float>(), all[k].first, 1e-5);
    }
  }
  // A single query (its own code path) ranks as in the batch.
  EXPECT_TRUE(torch::equal(db.search(q.narrow(0, 3, 1), 3).indices[0], top.indices[3]));
  // Excluding a subject never returns it.
  const auto ex = db.search(q, 5, std::vector<std::string>(10, "s3"));
  for (int i = 0; i < 10; ++i)
    for (int k = 0; k < 5; ++k) EXPECT_NE(db.item(ex.indices[i][k].item<std::int64_t>()).subject, "s3");
  EXPECT_THROW(db.search(q, 201), Error);
  EXPECT_THROW(db.search(torch::randn({2, 15}), 1), Error);
  test::TempDir dir;
  db.save(dir.path());
  const auto back = ContextDatabase::load(dir.path());
  EXPECT_EQ(back.size(), 200);
  EXPECT_EQ(back.item(17).subject, "s3");
  EXPECT_TRUE(torch::equal(back.search(q, 3).indices, top.indices));
}

}  // namespace
}  // namespace ragruss::rag
