#include "ragruss/rag/search_kernel.h"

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
float quantise(const float* v, std::int64_t dim, float code_max, std::int32_t offset, Code* codes, float* err_norm,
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
    const double d = static_cast<double>(v[j]) - recon;                       // exact in double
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

#ifdef RAGRUSS_RAG_X86_KERNELS
__attribute__((target("avx2,fma"))) float exact_dot_avx2(const float* a, const float* b, std::int64_t dim) {
  __m256d acc0 = _mm256_setzero_pd(), acc1 = _mm256_setzero_pd(), acc2 = _mm256_setzero_pd(),
          acc3 = _mm256_setzero_pd();
  std::int64_t j = 0;
  for (; j + 16 <= dim; j += 16) {
    const __m256 a0 = _mm256_loadu_ps(a + j), a1 = _mm256_loadu_ps(a + j + 8);
    const __m256 b0 = _mm256_loadu_ps(b + j), b1 = _mm256_loadu_ps(b + j + 8);
    acc0 = _mm256_fmadd_pd(_mm256_cvtps_pd(_mm256_castps256_ps128(a0)), _mm256_cvtps_pd(_mm256_castps256_ps128(b0)), acc0);
    acc1 = _mm256_fmadd_pd(_mm256_cvtps_pd(_mm256_extractf128_ps(a0, 1)), _mm256_cvtps_pd(_mm256_extractf128_ps(b0, 1)), acc1);
    acc2 = _mm256_fmadd_pd(_mm256_cvtps_pd(_mm256_castps256_ps128(a1)), _mm256_cvtps_pd(_mm256_castps256_ps128(b1)), acc2);
    acc3 = _mm256_fmadd_pd(_mm256_cvtps_pd(_mm256_extractf128_ps(a1, 1)), _mm256_cvtps_pd(_mm256_extractf128_ps(b1, 1)), acc3);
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
    const __m128i sums = _mm_sub_epi32(_mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256(h, 1)), offset);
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
    c.scale[i] = quantise(rows + r * dim, dim, kRowCodeMax, kRowOffset, c.codes.data() + r * c.stride, &c.err_norm[i],
                          &c.code_norm[i], &norm);
    c.max_row_norm = std::max(c.max_row_norm, norm);
  }
  return c;
}

CompactQuery quantise_query(const float* query, std::int64_t dim, std::int64_t stride) {
  CompactQuery q;
  q.codes.assign(static_cast<std::size_t>(stride), 0);
  float code_norm = 0.0f;
  q.scale = quantise(query, dim, kQueryCodeMax, 0, q.codes.data(), &q.err_norm, &code_norm, &q.norm);
  for (auto c : q.codes) q.code_sum += c;
  return q;
}

void approx_scores(const CompactRows& rows, const CompactQuery& q, float* out, Isa isa) {
  RAGRUSS_CHECK(static_cast<std::int64_t>(q.codes.size()) == rows.stride, "approx_scores: query of stride "
                                                                              << q.codes.size() << " for rows of stride " << rows.stride);
#ifdef RAGRUSS_RAG_X86_KERNELS
  if (isa == Isa::kAvx2) return approx_avx2(rows, q, out);
#endif
  approx_scalar(rows, q, out);
}

}  // namespace ragruss::rag::kernel
