#pragma once
// Kernels behind ContextDatabase::search (no torch here). Two kinds of dot products:
//  - the canonical exact score: fp32 inputs, products and sums in double in one fixed order (16 lanes,
//    then a fixed tree), rounded to float once. The same bits on every CPU, for every batch size and
//    row position (a BLAS gemv/gemm is not: its rounding depends on the row's position and the call).
//  - a compact approximate score: int8 codes of rows and query (one scale each), an exact int32 dot,
//    and a rigorous bound on |approx - exact| that the search uses to decide which rows to re-score.
//  - a projected approximate score for rows near a low-dimensional subspace (trained embeddings are:
//    16 principal directions hold 99.9% of make demo's database): fp32 coordinates in m orthonormal
//    directions and a bound on the part of each row outside them.
// Each has an AVX2 version (compiled with target attributes, chosen at run time) and a portable
// scalar one; both return identical results (the int dot is exact, the double sums use one order).
#include <cstdint>
#include <vector>

namespace ragruss::rag::kernel {

enum class Isa { kScalar, kAvx2 };
Isa best_isa();  // kAvx2 when the CPU has AVX2 + FMA (x86-64 builds), else kScalar
const char* isa_name(Isa isa);

// Canonical exact score <a, b> of two dim-long fp32 vectors.
float exact_dot(const float* a, const float* b, std::int64_t dim, Isa isa);

// int8 copy of N rows: row r ~= scale[r] * (codes[r * stride + j] - 128), codes - 128 in [-127, 127]
// (stored offset by 128 as uint8 so AVX2 multiplies them unsigned x signed query codes directly),
// padding = 128 (zero).
struct CompactRows {
  std::int64_t rows = 0;
  std::int64_t dim = 0;
  std::int64_t stride = 0;          // dim rounded up to 64 (bytes per row)
  std::vector<std::uint8_t> codes;  // (rows, stride), value + 128
  std::vector<float> scale;         // (rows) >= 0
  std::vector<float> err_norm;      // (rows) upper bound on ||row - scale * codes||_2
  std::vector<float> code_norm;     // (rows) upper bound on ||scale * codes||_2
  float max_row_norm = 0.0f;        // upper bound on every ||row||_2
  std::size_t bytes() const { return codes.size() + 3 * sizeof(float) * scale.size(); }
};
// rows: (n, dim) fp32, finite. dim in [1, 65536] (int32 sums stay exact).
CompactRows build_compact(const float* rows, std::int64_t n, std::int64_t dim);

// The query's codes are in [-32, 32]: four products (255 x 32) still fit vpmaddubsw's int16 lanes.
struct CompactQuery {
  std::vector<std::int8_t> codes;  // (stride) signed codes in [-32, 32], zero padded
  std::int32_t code_sum = 0;       // sum of codes (removes the rows' +128 offset)
  float scale = 0.0f;              // query ~= scale * codes
  float norm = 0.0f;               // upper bound on ||query||_2
  float err_norm = 0.0f;           // upper bound on ||query - scale * codes||_2
};
CompactQuery quantize_query(const float* query, std::int64_t dim, std::int64_t stride);

// out[r] = q.scale * rows.scale[r] * <q.codes, codes_r> for r in [0, rows.rows); out: (rows) float.
void approx_scores(const CompactRows& rows, const CompactQuery& q, float* out, Isa isa);

// Bound on |approx_scores(r) - exact_dot(query, row r)|, both as computed, all rounding included:
// q.norm * err_norm[r] + q.err_norm * code_norm[r] (quantisation, Cauchy-Schwarz) + slack, where slack
// (rounding_slack) is 1e-6 x (1 + 4 ||q|| max||row||): the float rounding of the approximate score
// (<= 3u |approx|), of the exact score (<= u |exact|) and of the bound itself is below 4e-7 x that.
inline float rounding_slack(const CompactRows& rows, const CompactQuery& q) {
  return 1e-6f * (1.0f + 4.0f * q.norm * rows.max_row_norm);
}
inline float approx_error_bound(const CompactRows& rows, const CompactQuery& q, std::int64_t r, float slack) {
  const auto i = static_cast<std::size_t>(r);
  return q.norm * rows.err_norm[i] + q.err_norm * rows.code_norm[i] + slack;
}

// Projection onto m orthonormal directions B (m, dim). For a row e: z_e = fp32(B e) and
// resid_e >= ||(I - B^T B) e||. For a query q the same, and then for every row
//   |projected_scores(r) - exact_dot(q, e_r)| <= q.resid * resid_r + q.bound_const
// (derivation in search_kernel.cpp; every rounding included). Any basis keeps that true: a good one
// (the principal directions) only makes resid small, hence the bound tight.
struct ProjectedRows {
  std::int64_t rows = 0;
  std::int64_t dim = 0;
  std::int64_t m = 0;         // directions, a multiple of 8; 0 = no projection
  std::vector<double> basis;  // (m, dim), rows orthonormal to rounding
  std::vector<float> z;       // (rows, m)
  std::vector<float> resid;   // (rows)
  double gram_err = 0.0;      // >= ||I - B B^T||_F
  double max_z = 0.0;         // >= ||B e|| for every row
  double max_zf = 0.0;        // >= ||z_e|| for every row
  double max_z_err = 0.0;     // >= ||z_e - B e|| for every row
  double max_row_norm = 0.0;  // >= ||e|| for every row
  std::size_t bytes() const { return sizeof(float) * (z.size() + resid.size()); }
};
// The m_max principal directions of rows (n, dim): eigenvectors of the second moment sum e e^T over
// an even sample of at most 16,384 rows, largest eigenvalue first; (m_max, dim) double, row-major.
// dim <= 2048.
std::vector<double> principal_basis(const float* rows, std::int64_t n, std::int64_t dim, std::int64_t m_max);
// The projection on the first m (a multiple of 8, <= basis rows) of the directions in basis.
ProjectedRows build_projected(const float* rows, std::int64_t n, std::int64_t dim, const std::vector<double>& basis,
                              std::int64_t m);
// The same for several m at once (one double projection on the largest).
std::vector<ProjectedRows> build_projected(const float* rows, std::int64_t n, std::int64_t dim,
                                           const std::vector<double>& basis, const std::vector<std::int64_t>& ms);

struct ProjectedQuery {
  std::vector<float> z;      // (m) fp32(B q)
  float resid = 0.0f;        // >= ||(I - B^T B) q||
  float bound_const = 0.0f;  // the part of the bound that does not depend on the row
};
ProjectedQuery project_query(const ProjectedRows& p, const float* query);

// out[r] = <q.z, z_r> in fp32 (FMA lanes j % 8, fixed combine), r in [0, p.rows).
void projected_scores(const ProjectedRows& p, const ProjectedQuery& q, float* out, Isa isa);

}  // namespace ragruss::rag::kernel
