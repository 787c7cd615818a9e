#include "search_kernel.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

#include "ragruss/core/error.h"

#if (defined(__x86_64__) || defined(__i386__)) && (defined(__GNUC__) || defined(__clang__))
#define RAGRUSS_RAG_X86_KERNELS 1
#include <immintrin.h>
#endif

namespace ragruss::rag::kernel {

namespace {

constexpr std::int64_t kCodeAlign = 64;  // bytes of codes per step: two AVX2 registers
constexpr float kRowCodeMax = 127.0f;    // row codes in [-127, 127], stored + 128 in [1, 255]
constexpr float kQueryCodeMax = 32.0f;   // query codes in [-32, 32]: 4 x 255 x 32 = 32640 fits int16
constexpr std::int32_t kRowOffset = 128;

// float(x) rounded towards +inf: an upper bound on the double x >= 0.
float up(double x) {
  const float f = static_cast<float>(x);
  return static_cast<double>(f) >= x ? f : std::nextafter(f, std::numeric_limits<float>::infinity());
}

// Quantises v (dim) into codes (stride, zero padded); returns the scale (0 for a zero vector) and
// upper bounds on ||v - scale * codes|| and ||scale * codes|| (and ||v|| in *norm when asked).
template <class Code>
float quantize(const float* v, std::int64_t dim, float code_max, std::int32_t offset, Code* codes, float* err_norm,
               float* code_norm, float* norm) {
  float m = 0.0f;
  for (std::int64_t j = 0; j < dim; ++j) m = std::max(m, std::fabs(v[j]));
  const float scale = m / code_max;
  double err2 = 0.0, code2 = 0.0, norm2 = 0.0;
  for (std::int64_t j = 0; j < dim; ++j) {
    float c = scale > 0.0f ? std::nearbyint(v[j] / scale) : 0.0f;
    c = std::min(code_max, std::max(-code_max, c));
    codes[j] = static_cast<Code>(static_cast<std::int32_t>(c) + offset);
    const double recon = static_cast<double>(scale) * static_cast<double>(c);  // exact in double
    const double d = static_cast<double>(v[j]) - recon;                        // exact in double
    err2 += d * d;
    code2 += recon * recon;
    norm2 += static_cast<double>(v[j]) * static_cast<double>(v[j]);
  }
  // The double sums carry a relative error below 1e-12 for dim <= 65536: pad by that, round up.
  *err_norm = up(std::sqrt(err2) * (1.0 + 1e-12));
  *code_norm = up(std::sqrt(code2) * (1.0 + 1e-12));
  if (norm) *norm = up(std::sqrt(norm2) * (1.0 + 1e-12));
  return scale;
}

// The fixed order: element j goes to lane j % 16 (sequentially in j), then lanes combine as
// s_m = (p[m] + p[m + 4]) + (p[m + 8] + p[m + 12]), total = (s_0 + s_1) + (s_2 + s_3).
// float x float is exact in double, so an FMA and a multiply-add give the same bits.
float combine(const double* p) {
  double s[4];
  for (int m = 0; m < 4; ++m) s[m] = (p[m] + p[m + 4]) + (p[m + 8] + p[m + 12]);
  return static_cast<float>((s[0] + s[1]) + (s[2] + s[3]));
}

float exact_dot_scalar(const float* a, const float* b, std::int64_t dim) {
  double p[16] = {0.0};
  for (std::int64_t j = 0; j < dim; ++j) p[j % 16] += static_cast<double>(a[j]) * static_cast<double>(b[j]);
  return combine(p);
}

void approx_scalar(const CompactRows& rows, const CompactQuery& q, float* out) {
  for (std::int64_t r = 0; r < rows.rows; ++r) {
    const std::uint8_t* c = rows.codes.data() + r * rows.stride;
    std::int32_t acc = 0;
    for (std::int64_t j = 0; j < rows.stride; ++j)
      acc += static_cast<std::int32_t>(q.codes[j]) * (static_cast<std::int32_t>(c[j]) - kRowOffset);
    const float s = q.scale * rows.scale[static_cast<std::size_t>(r)];
    out[r] = s * static_cast<float>(acc);
  }
}

// One projected score in the AVX2 order: lane l = j % 8 accumulates fma(q_j, z_j, .) in j order, then
// ((l0 + l1) + (l2 + l3)) + ((l4 + l5) + (l6 + l7)).
float projected_one(const float* q, const float* z, std::int64_t m) {
  float l[8] = {0.0f};
  for (std::int64_t j = 0; j < m; ++j) l[j % 8] = std::fma(q[j], z[j], l[j % 8]);
  return ((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7]));
}

void projected_scalar(const ProjectedRows& p, const ProjectedQuery& q, float* out) {
  for (std::int64_t r = 0; r < p.rows; ++r) out[r] = projected_one(q.z.data(), p.z.data() + r * p.m, p.m);
}

#ifdef RAGRUSS_RAG_X86_KERNELS
__attribute__((target("avx2,fma"))) float exact_dot_avx2(const float* a, const float* b, std::int64_t dim) {
  __m256d acc0 = _mm256_setzero_pd(), acc1 = _mm256_setzero_pd(), acc2 = _mm256_setzero_pd(),
          acc3 = _mm256_setzero_pd();
  std::int64_t j = 0;
  for (; j + 16 <= dim; j += 16) {
    const __m256 a0 = _mm256_loadu_ps(a + j), a1 = _mm256_loadu_ps(a + j + 8);
    const __m256 b0 = _mm256_loadu_ps(b + j), b1 = _mm256_loadu_ps(b + j + 8);
    acc0 =
        _mm256_fmadd_pd(_mm256_cvtps_pd(_mm256_castps256_ps128(a0)), _mm256_cvtps_pd(_mm256_castps256_ps128(b0)), acc0);
    acc1 = _mm256_fmadd_pd(_mm256_cvtps_pd(_mm256_extractf128_ps(a0, 1)), _mm256_cvtps_pd(_mm256_extractf128_ps(b0, 1)),
                           acc1);
    acc2 =
        _mm256_fmadd_pd(_mm256_cvtps_pd(_mm256_castps256_ps128(a1)), _mm256_cvtps_pd(_mm256_castps256_ps128(b1)), acc2);
    acc3 = _mm256_fmadd_pd(_mm256_cvtps_pd(_mm256_extractf128_ps(a1, 1)), _mm256_cvtps_pd(_mm256_extractf128_ps(b1, 1)),
                           acc3);
  }
  alignas(32) double p[16];
  _mm256_store_pd(p, acc0);
  _mm256_store_pd(p + 4, acc1);
  _mm256_store_pd(p + 8, acc2);
  _mm256_store_pd(p + 12, acc3);
  for (; j < dim; ++j) p[j % 16] += static_cast<double>(a[j]) * static_cast<double>(b[j]);
  return combine(p);
}

__attribute__((target("avx2,fma"))) inline __m256i at(const void* p) {
  return _mm256_loadu_si256(static_cast<const __m256i*>(p));
}

__attribute__((target("avx2,fma"))) inline __m256i dot_step(__m256i acc, const std::uint8_t* row, const std::int8_t* q,
                                                            __m256i ones) {
  // 64 codes: (row code + 128) (uint8) x query code (int8, |.| <= 32) -> pairs summed to int16 by
  // vpmaddubsw, two of those added in int16 without overflow (4 x 255 x 32 = 32640), then -> int32.
  // The +128 is taken off once per row: 128 x sum(q).
  const __m256i p0 = _mm256_maddubs_epi16(at(row), at(q));
  const __m256i p1 = _mm256_maddubs_epi16(at(row + 32), at(q + 32));
  return _mm256_add_epi32(acc, _mm256_madd_epi16(_mm256_add_epi16(p0, p1), ones));
}

__attribute__((target("avx2,fma"))) void approx_avx2(const CompactRows& rows, const CompactQuery& q, float* out) {
  const std::int64_t n = rows.rows, stride = rows.stride;
  const std::uint8_t* base = rows.codes.data();
  const __m256i ones = _mm256_set1_epi16(1);
  const __m128i offset = _mm_set1_epi32(kRowOffset * q.code_sum);
  const __m128 qscale = _mm_set1_ps(q.scale);
  std::int64_t r = 0;
  for (; r + 4 <= n; r += 4) {  // four rows (1 KB at dim 256) per pass over the query
    const std::uint8_t* p0 = base + r * stride;
    __m256i a0 = _mm256_setzero_si256(), a1 = a0, a2 = a0, a3 = a0;
    for (std::int64_t j = 0; j < stride; j += kCodeAlign) {
      const std::int8_t* qc = q.codes.data() + j;
      a0 = dot_step(a0, p0 + j, qc, ones);
      a1 = dot_step(a1, p0 + stride + j, qc, ones);
      a2 = dot_step(a2, p0 + 2 * stride + j, qc, ones);
      a3 = dot_step(a3, p0 + 3 * stride + j, qc, ones);
    }
    // Horizontal sums (exact integers, so any order): [sum a0, sum a1, sum a2, sum a3].
    const __m256i h = _mm256_hadd_epi32(_mm256_hadd_epi32(a0, a1), _mm256_hadd_epi32(a2, a3));
    const __m128i sums =
        _mm_sub_epi32(_mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256(h, 1)), offset);
    const __m128 s = _mm_mul_ps(qscale, _mm_loadu_ps(rows.scale.data() + r));  // as the scalar q.scale * scale[r]
    _mm_storeu_ps(out + r, _mm_mul_ps(s, _mm_cvtepi32_ps(sums)));
  }
  for (; r < n; ++r) {
    const std::uint8_t* p0 = base + r * stride;
    __m256i a0 = _mm256_setzero_si256();
    for (std::int64_t j = 0; j < stride; j += kCodeAlign) a0 = dot_step(a0, p0 + j, q.codes.data() + j, ones);
    const __m128i s4 = _mm_add_epi32(_mm256_castsi256_si128(a0), _mm256_extracti128_si256(a0, 1));
    const __m128i s2 = _mm_add_epi32(s4, _mm_unpackhi_epi64(s4, s4));
    const std::int32_t acc = _mm_cvtsi128_si32(_mm_add_epi32(s2, _mm_shuffle_epi32(s2, 1))) - kRowOffset * q.code_sum;
    const float s = q.scale * rows.scale[static_cast<std::size_t>(r)];
    out[r] = s * static_cast<float>(acc);
  }
}
__attribute__((target("avx2,fma"))) void projected_avx2(const ProjectedRows& p, const ProjectedQuery& q, float* out) {
  const std::int64_t n = p.rows, m = p.m;
  const float* z = p.z.data();
  const float* qz = q.z.data();
  std::int64_t r = 0;
  for (; r + 8 <= n; r += 8) {  // eight rows per pass: lanes by hadd, no per-row horizontal sum
    __m256 a[8];
    for (int i = 0; i < 8; ++i) a[i] = _mm256_setzero_ps();
    for (std::int64_t j = 0; j < m; j += 8) {
      const __m256 qj = _mm256_loadu_ps(qz + j);
      for (int i = 0; i < 8; ++i) a[i] = _mm256_fmadd_ps(qj, _mm256_loadu_ps(z + (r + i) * m + j), a[i]);
    }
    // hadd(hadd(a0, a1), hadd(a2, a3)) = [A0lo A1lo A2lo A3lo | A0hi A1hi A2hi A3hi] with
    // Alo = (l0 + l1) + (l2 + l3), Ahi = (l4 + l5) + (l6 + l7): the scalar order.
    const __m256 h0 = _mm256_hadd_ps(_mm256_hadd_ps(a[0], a[1]), _mm256_hadd_ps(a[2], a[3]));
    const __m256 h1 = _mm256_hadd_ps(_mm256_hadd_ps(a[4], a[5]), _mm256_hadd_ps(a[6], a[7]));
    const __m256 lo = _mm256_permute2f128_ps(h0, h1, 0x20), hi = _mm256_permute2f128_ps(h0, h1, 0x31);
    _mm256_storeu_ps(out + r, _mm256_add_ps(lo, hi));
  }
  for (; r < n; ++r) out[r] = projected_one(qz, z + r * m, m);
}

#endif

}  // namespace

Isa best_isa() {
#ifdef RAGRUSS_RAG_X86_KERNELS
  static const Isa isa = [] {
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") ? Isa::kAvx2 : Isa::kScalar;
  }();
  return isa;
#else
  return Isa::kScalar;
#endif
}

const char* isa_name(Isa isa) { return isa == Isa::kAvx2 ? "avx2" : "scalar"; }

float exact_dot(const float* a, const float* b, std::int64_t dim, Isa isa) {
#ifdef RAGRUSS_RAG_X86_KERNELS
  if (isa == Isa::kAvx2) return exact_dot_avx2(a, b, dim);
#endif
  return exact_dot_scalar(a, b, dim);
}

CompactRows build_compact(const float* rows, std::int64_t n, std::int64_t dim) {
  RAGRUSS_CHECK(n >= 0 && dim >= 1 && dim <= 65536, "compact rows: dim " << dim << " is out of range [1, 65536]");
  CompactRows c;
  c.rows = n;
  c.dim = dim;
  c.stride = (dim + kCodeAlign - 1) / kCodeAlign * kCodeAlign;
  c.codes.assign(static_cast<std::size_t>(n * c.stride), static_cast<std::uint8_t>(kRowOffset));
  c.scale.resize(static_cast<std::size_t>(n));
  c.err_norm.resize(static_cast<std::size_t>(n));
  c.code_norm.resize(static_cast<std::size_t>(n));
  for (std::int64_t r = 0; r < n; ++r) {
    const auto i = static_cast<std::size_t>(r);
    float norm = 0.0f;
    c.scale[i] = quantize(rows + r * dim, dim, kRowCodeMax, kRowOffset, c.codes.data() + r * c.stride, &c.err_norm[i],
                          &c.code_norm[i], &norm);
    c.max_row_norm = std::max(c.max_row_norm, norm);
  }
  return c;
}

CompactQuery quantize_query(const float* query, std::int64_t dim, std::int64_t stride) {
  CompactQuery q;
  q.codes.assign(static_cast<std::size_t>(stride), 0);
  float code_norm = 0.0f;
  q.scale = quantize(query, dim, kQueryCodeMax, 0, q.codes.data(), &q.err_norm, &code_norm, &q.norm);
  for (auto c : q.codes) q.code_sum += c;
  return q;
}

void approx_scores(const CompactRows& rows, const CompactQuery& q, float* out, Isa isa) {
  RAGRUSS_CHECK(static_cast<std::int64_t>(q.codes.size()) == rows.stride,
                "approx_scores: query of stride " << q.codes.size() << " for rows of stride " << rows.stride);
#ifdef RAGRUSS_RAG_X86_KERNELS
  if (isa == Isa::kAvx2) return approx_avx2(rows, q, out);
#endif
  approx_scalar(rows, q, out);
}

// --- Projection -------------------------------------------------------------------------------------
//
// Notation: B (m, dim) the basis, G = B B^T, g >= ||I - G||_F, P = B^T B; for a vector v: z_v = B v
// (real), zd_v its double evaluation, zf_v = fp32(zd_v) what is stored, rho_v >= ||(I - P) v||.
// For a query q and a row e (real arithmetic):
//   <q, e> = <Pq, e> + <(I - P)q, Pe> + <(I - P)q, (I - P)e>
//   <Pq, e> = <z_q, z_e>;  <(I - P)q, Pe> = <B(I - P)q, z_e> = <(I - G) z_q, z_e>, so
//   |<q, e> - <z_q, z_e>| <= g ||z_q|| ||z_e|| + rho_q rho_e.
//   |<z_q, z_e> - <zf_q, zf_e>| <= ||zf_q - z_q|| ||zf_e|| + ||z_q|| ||zf_e - z_e||.
//   |fl32 dot(zf_q, zf_e) - <zf_q, zf_e>| <= gamma_m ||zf_q|| ||zf_e||   (any order, FMA or not).
// rho_v: ||(I - P)v||^2 = ||v||^2 - 2 ||z_v||^2 + z_v^T G z_v <= ||v||^2 - ||z_v||^2 + g ||z_v||^2.
// zd_v: each coordinate is a dim-term double dot, |zd - z| <= gamma_dim(double) (1 + g) ||v|| per
// coordinate, so ||zd_v - z_v|| <= eta_v = sqrt(m) gamma_dim(double) (1 + g) ||v||.
// The rest: the exact score's own rounding (u |<q, e>|) and the float evaluation of the bound and of
// approx -/+ bound (a few u of |approx| + bound), covered by 8u (1 + S + c0) with S >= ||q|| ||e||.
namespace {
constexpr double kU32 = 1.0 / (1 << 24);
constexpr double kU64 = 1.0 / 9007199254740992.0;  // 2^-53
double gamma_of(double n, double u) { return n * u / (1.0 - n * u); }

struct Projected1 {
  double zd_norm2 = 0.0, zf_norm2 = 0.0, err2 = 0.0, norm2 = 0.0;
};
double norm2_of(const float* v, std::int64_t dim) {
  double s = 0.0;
  for (std::int64_t j = 0; j < dim; ++j) s += static_cast<double>(v[j]) * v[j];
  return s;
}
// The per-vector quantities from zd (m doubles) and ||v||^2 (norm2_of); writes zf.
Projected1 finish_one(const double* zd, std::int64_t m, double norm2, float* zf) {
  Projected1 o;
  o.norm2 = norm2;
  for (std::int64_t j = 0; j < m; ++j) {
    zf[j] = static_cast<float>(zd[j]);
    const double d = static_cast<double>(zf[j]) - zd[j];
    o.err2 += d * d;
    o.zd_norm2 += zd[j] * zd[j];
    o.zf_norm2 += static_cast<double>(zf[j]) * zf[j];
  }
  return o;
}
// Upper bounds (double sums of at most 2048 + m terms: relative error < 1e-12, padded).
double up_sqrt(double x) { return std::sqrt(std::max(0.0, x)) * (1.0 + 1e-12) + 1e-300; }

struct VectorBounds {
  double norm, z, zf, z_err, resid;  // >= ||v||, ||z_v||, ||zf_v||, ||zf_v - z_v||, ||(I - P) v||
};
VectorBounds bounds_of(const Projected1& o, std::int64_t m, std::int64_t dim, double g) {
  VectorBounds b;
  b.norm = up_sqrt(o.norm2);
  const double eta = std::sqrt(static_cast<double>(m)) * gamma_of(static_cast<double>(dim), kU64) * (1.0 + g) * b.norm;
  const double zd = std::sqrt(o.zd_norm2);
  b.z = up_sqrt(o.zd_norm2) + eta;
  b.zf = up_sqrt(o.zf_norm2);
  b.z_err = up_sqrt(o.err2) + eta;
  const double zlow = std::max(0.0, zd * (1.0 - 1e-12) - eta);
  // The subtraction cancels: the double error of norm2 and zd^2 is below 1e-12 of norm2, padded.
  b.resid = up_sqrt(o.norm2 - zlow * zlow + g * b.z * b.z + 1e-12 * o.norm2);
  return b;
}
}  // namespace

std::vector<double> principal_basis(const float* rows, std::int64_t n, std::int64_t dim, std::int64_t m_max) {
  RAGRUSS_CHECK(dim >= 1 && dim <= 2048 && m_max >= 1 && m_max <= dim && n >= 1,
                "principal_basis: " << m_max << " directions of " << n << " x " << dim << " rows");
  constexpr std::int64_t kSample = 16384;
  const std::int64_t s = std::min(n, kSample);
  Eigen::MatrixXd a(s, dim);
  for (std::int64_t i = 0; i < s; ++i) {
    const std::int64_t r = i * n / s;  // even sample, in order
    for (std::int64_t j = 0; j < dim; ++j) a(i, j) = rows[r * dim + j];
  }
  const Eigen::MatrixXd moment = a.transpose() * a;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(moment);
  RAGRUSS_CHECK(eig.info() == Eigen::Success, "principal_basis: the eigensolver did not converge");
  std::vector<double> basis(static_cast<std::size_t>(m_max * dim));
  for (std::int64_t i = 0; i < m_max; ++i)  // eigenvalues ascend: the last columns first
    for (std::int64_t j = 0; j < dim; ++j) basis[i * dim + j] = eig.eigenvectors()(j, dim - 1 - i);
  return basis;
}

std::vector<ProjectedRows> build_projected(const float* rows, std::int64_t n, std::int64_t dim,
                                           const std::vector<double>& basis, const std::vector<std::int64_t>& ms) {
  RAGRUSS_CHECK(!ms.empty(), "build_projected: no m");
  const std::int64_t m_max = *std::max_element(ms.begin(), ms.end());
  for (const auto m : ms)
    RAGRUSS_CHECK(m >= 8 && m % 8 == 0 && m <= dim && static_cast<std::int64_t>(basis.size()) >= m_max * dim,
                  "build_projected: " << m << " directions (a multiple of 8, at most " << dim << ") from a basis of "
                                      << basis.size() / static_cast<std::size_t>(dim));
  const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> b(basis.data(), m_max,
                                                                                                   dim);
  // g: ||I - B B^T||_F in double (m^2 dim-term dots, error < dim 2^-53 (1 + ...) each), padded. The
  // first m rows of B have a Gram matrix that is a leading block of this one: g bounds theirs too.
  const Eigen::MatrixXd gram = b * b.transpose();
  const double g = ((Eigen::MatrixXd::Identity(m_max, m_max) - gram).norm() +
                    m_max * gamma_of(static_cast<double>(dim), kU64) * 2.0) *
                   (1.0 + 1e-12);
  RAGRUSS_CHECK(g < 1e-6, "build_projected: the basis is not orthonormal (||I - B B^T|| = " << g << ")");
  std::vector<ProjectedRows> out(ms.size());
  for (std::size_t i = 0; i < ms.size(); ++i) {
    auto& p = out[i];
    p.rows = n;
    p.dim = dim;
    p.m = ms[i];
    p.basis.assign(basis.begin(), basis.begin() + p.m * dim);
    p.gram_err = g;
    p.z.resize(static_cast<std::size_t>(n * p.m));
    p.resid.resize(static_cast<std::size_t>(n));
  }
  constexpr std::int64_t kBlock = 4096;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> blk, zd;
  for (std::int64_t r0 = 0; r0 < n; r0 += kBlock) {
    const std::int64_t nb = std::min(kBlock, n - r0);
    blk = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(rows + r0 * dim, nb,
                                                                                                  dim)
              .cast<double>();
    zd.noalias() = blk * b.transpose();  // (nb, m_max); a prefix of each row is the projection on fewer
    for (std::int64_t i = 0; i < nb; ++i) {
      const std::int64_t r = r0 + i;
      const double norm2 = norm2_of(rows + r * dim, dim);  // once per row, for every m
      for (auto& p : out) {
        const auto o = finish_one(zd.data() + i * m_max, p.m, norm2, p.z.data() + r * p.m);
        const auto v = bounds_of(o, p.m, dim, g);
        p.resid[static_cast<std::size_t>(r)] = up(v.resid);
        p.max_z = std::max(p.max_z, v.z);
        p.max_zf = std::max(p.max_zf, v.zf);
        p.max_z_err = std::max(p.max_z_err, v.z_err);
        p.max_row_norm = std::max(p.max_row_norm, v.norm);
      }
    }
  }
  return out;
}

ProjectedRows build_projected(const float* rows, std::int64_t n, std::int64_t dim, const std::vector<double>& basis,
                              std::int64_t m) {
  return std::move(build_projected(rows, n, dim, basis, std::vector<std::int64_t>{m}).front());
}

ProjectedQuery project_query(const ProjectedRows& p, const float* query) {
  ProjectedQuery q;
  q.z.resize(static_cast<std::size_t>(p.m));
  std::vector<double> zd(static_cast<std::size_t>(p.m));
  for (std::int64_t i = 0; i < p.m; ++i) {
    double acc = 0.0;
    for (std::int64_t j = 0; j < p.dim; ++j) acc += p.basis[static_cast<std::size_t>(i * p.dim + j)] * query[j];
    zd[static_cast<std::size_t>(i)] = acc;
  }
  const auto o = finish_one(zd.data(), p.m, norm2_of(query, p.dim), q.z.data());
  const auto v = bounds_of(o, p.m, p.dim, p.gram_err);
  q.resid = up(v.resid);
  const double c0 = gamma_of(static_cast<double>(p.m), kU32) * v.zf * p.max_zf  // fp32 dot
                    + v.z_err * p.max_zf + v.z * p.max_z_err                    // fp32 coordinates
                    + p.gram_err * v.z * p.max_z;                               // B not exactly orthonormal
  const double s = std::max(v.norm * p.max_row_norm, v.zf * p.max_zf) * 1.001;
  q.bound_const = up((c0 + 8.0 * kU32 * (1.0 + s + c0)) * (1.0 + 1e-9));
  return q;
}

void projected_scores(const ProjectedRows& p, const ProjectedQuery& q, float* out, Isa isa) {
  RAGRUSS_CHECK(static_cast<std::int64_t>(q.z.size()) == p.m && p.m > 0,
                "projected_scores: a query of " << q.z.size() << " coordinates for rows of " << p.m);
#ifdef RAGRUSS_RAG_X86_KERNELS
  if (isa == Isa::kAvx2) return projected_avx2(p, q, out);
#endif
  projected_scalar(p, q, out);
}

}  // namespace ragruss::rag::kernel
