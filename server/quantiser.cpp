#include "server/quantiser.h"

#include <algorithm>
#include <bit>
#include <cassert>
#include <cmath>
#include <limits>

#include "common/coding/bitplane_coder.h"
#include "common/error.h"

// The SIMD kernels are built for their own targets (gnu::target) and picked
// at run time, so every x86-64 build has them, whatever its -march (the
// sanitizer build has none).
#if defined(__x86_64__)
#define FWVR_QUANTISER_SIMD 1
#include <immintrin.h>
#endif

namespace fwvr {

QuantisedBand quantise_band(const HalfSpectrum& band, int level, BandKind kind) {
  require(!band.empty(), "quantiser: empty band");
  require(level >= 1, "quantiser: band level must be >= 1, got " + std::to_string(level));
  assert(static_cast<int>(kind) >= 0 && static_cast<int>(kind) <= 3);  // BandKind values only
  const size_t n = 2 * band.count();
  const float* x = reinterpret_cast<const float*>(band.data());
  float max_abs = 0.f;
  for (size_t i = 0; i < n; ++i) max_abs = std::max(max_abs, std::fabs(x[i]));
  require(std::isfinite(max_abs), "quantiser: band of level " + std::to_string(level) + " has a non-finite value");
  bool has_nan = false;  // std::max drops NaN when it is the second argument
  for (size_t i = 0; i < n; ++i) has_nan |= std::isnan(x[i]);
  require(!has_nan, "quantiser: band of level " + std::to_string(level) + " has a NaN");

  QuantisedBand q;
  q.level = level;
  q.kind = kind;
  q.size = band.size();
  q.values.assign(n, 0);
  if (max_abs == 0.f) return q;  // scale 0: all-zero band
  float scale = max_abs / 32767.f;
  if (scale == 0.f) scale = std::numeric_limits<float>::denorm_min();  // max_abs below 32767 denormals
  q.scale = scale;
  // Rounding in double: x / scale is then exact to 1e-16, so |x/scale - q| <= 1/2
  // up to that; the clamp only catches max_abs / scale = 32767 + O(1e-7).
  const double inv = 1.0 / static_cast<double>(scale);
  int16_t* out = q.values.data();
  for (size_t i = 0; i < n; ++i) {
    const double v = std::nearbyint(static_cast<double>(x[i]) * inv);
    out[i] = static_cast<int16_t>(std::clamp(v, -32767.0, 32767.0));
  }
  return q;
}

namespace {

// The reference: the formulas of the header, one column at a time.
inline uint32_t quantise_row8_scalar(const float* c, float c_scale, double inv, double max_u, double* absu, uint32_t* mag,
                              uint8_t* top, uint16_t* flags, double& e, bool& ok) {
  double lane[2] = {0, 0};  // even and odd columns (the SSE kernel's lanes)
  uint32_t any = 0;
  for (int i = 0; i < 8; ++i) {
    const double u = static_cast<float>(c[i] * c_scale) * inv;
    const double a = std::fabs(u);
    ok &= a < max_u;  // false for NaN too
    const uint32_t q = a < max_u ? static_cast<uint32_t>(a) : 0;
    absu[i] = a;
    mag[i] = q;
    top[i] = static_cast<uint8_t>(std::bit_width(q));
    flags[i] = u < 0 ? coding::kNeg : uint16_t{0};  // a store either way: no branch on the sign
    lane[i & 1] += a * a;
    any |= q;
  }
  e += lane[0] + lane[1];
  return any;
}

#if defined(FWVR_QUANTISER_SIMD)
// In SSE, two doubles a register: bit_width(q) from the exponent of |u| (for
// |u| >= 1, floor keeps the binary exponent: bit_width(q) = biased exponent
// - 1022; 0 below 1); q from the truncating conversion (|u| < 2^30 < 2^31).
[[gnu::target("sse4.1")]] inline uint32_t quantise_row8_sse41(const float* c, float c_scale, double inv, double max_u,
                                                             double* absu, uint32_t* mag, uint8_t* top, uint16_t* flags,
                                                             double& e, bool& ok) {
  const __m128 scale = _mm_set1_ps(c_scale);
  const __m128d vinv = _mm_set1_pd(inv), vmax = _mm_set1_pd(max_u), zero = _mm_setzero_pd();
  const __m128d abs_mask = _mm_castsi128_pd(_mm_set1_epi64x(0x7FFFFFFFFFFFFFFFll));
  __m128d sum = _mm_setzero_pd();
  __m128i qs[2], tops[2], negs[2];
  int fine = 0xFF;
  for (int h = 0; h < 2; ++h) {
    const __m128 v = _mm_mul_ps(_mm_loadu_ps(c + 4 * h), scale);
    __m128i q2[2], t2[2], n2[2];
    for (int g = 0; g < 2; ++g) {
      const __m128d u = _mm_mul_pd(_mm_cvtps_pd(g == 0 ? v : _mm_movehl_ps(v, v)), vinv);
      const __m128d a = _mm_and_pd(u, abs_mask);
      _mm_storeu_pd(absu + 4 * h + 2 * g, a);
      sum = _mm_add_pd(sum, _mm_mul_pd(a, a));
      const __m128d in = _mm_cmplt_pd(a, vmax);  // false for NaN
      fine &= _mm_movemask_pd(in) << (4 * h + 2 * g) | ~(3 << (4 * h + 2 * g));
      const __m128i inmask = _mm_shuffle_epi32(_mm_castpd_si128(in), _MM_SHUFFLE(3, 3, 2, 0));  // lanes 0, 1
      q2[g] = _mm_and_si128(_mm_cvttpd_epi32(a), inmask);
      const __m128i ex = _mm_shuffle_epi32(_mm_srli_epi64(_mm_castpd_si128(a), 52), _MM_SHUFFLE(3, 3, 2, 0));
      t2[g] = _mm_and_si128(_mm_max_epi32(_mm_sub_epi32(ex, _mm_set1_epi32(1022)), _mm_setzero_si128()), inmask);
      n2[g] = _mm_shuffle_epi32(_mm_castpd_si128(_mm_cmplt_pd(u, zero)), _MM_SHUFFLE(3, 3, 2, 0));
    }
    qs[h] = _mm_unpacklo_epi64(q2[0], q2[1]);
    tops[h] = _mm_unpacklo_epi64(t2[0], t2[1]);
    negs[h] = _mm_unpacklo_epi64(n2[0], n2[1]);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(mag + 4 * h), qs[h]);
  }
  const __m128i t16 = _mm_packs_epi32(tops[0], tops[1]);
  _mm_storel_epi64(reinterpret_cast<__m128i*>(top), _mm_packus_epi16(t16, t16));
  const __m128i neg16 = _mm_and_si128(_mm_packs_epi32(negs[0], negs[1]), _mm_set1_epi16(coding::kNeg));
  __m128i* const fp = reinterpret_cast<__m128i*>(flags);
  _mm_storeu_si128(fp, neg16);
  e += _mm_cvtsd_f64(sum) + _mm_cvtsd_f64(_mm_unpackhi_pd(sum, sum));
  ok &= fine == 0xFF;
  const __m128i o = _mm_or_si128(qs[0], qs[1]);
  const __m128i o2 = _mm_or_si128(o, _mm_shuffle_epi32(o, _MM_SHUFFLE(1, 0, 3, 2)));
  return static_cast<uint32_t>(_mm_cvtsi128_si32(_mm_or_si128(o2, _mm_shuffle_epi32(o2, _MM_SHUFFLE(2, 3, 0, 1)))));
}

// In AVX2: 8 float products in one register, |u| four doubles at a time;
// the error sum adds the 128-bit halves of the squares in turn (the SSE
// kernel's order: lane 0 a0^2 + a2^2 + a4^2 + a6^2).
// The low 32 bits of each 64-bit lane, as four int32 in a 128-bit register.
[[gnu::target("avx2")]] inline __m128i narrow(__m256i x) {
  return _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(x, _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6)));
}

[[gnu::target("avx2")]] inline uint32_t quantise_row8_avx2(const float* c, float c_scale, double inv, double max_u,
                                                    double* absu, uint32_t* mag, uint8_t* top, uint16_t* flags,
                                                    double& e, bool& ok) {
  const __m256 v = _mm256_mul_ps(_mm256_loadu_ps(c), _mm256_set1_ps(c_scale));
  const __m256d vinv = _mm256_set1_pd(inv), vmax = _mm256_set1_pd(max_u);
  const __m256d abs_mask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7FFFFFFFFFFFFFFFll));
  __m128i q[2], t[2], n[2];
  __m128d sum = _mm_setzero_pd();
  int fine = 0xFF;
  for (int h = 0; h < 2; ++h) {
    const __m256d u = _mm256_mul_pd(_mm256_cvtps_pd(h == 0 ? _mm256_castps256_ps128(v) : _mm256_extractf128_ps(v, 1)), vinv);
    const __m256d a = _mm256_and_pd(u, abs_mask);
    _mm256_storeu_pd(absu + 4 * h, a);
    const __m256d a2 = _mm256_mul_pd(a, a);
    sum = _mm_add_pd(_mm_add_pd(sum, _mm256_castpd256_pd128(a2)), _mm256_extractf128_pd(a2, 1));
    const __m256d in = _mm256_cmp_pd(a, vmax, _CMP_LT_OQ);  // false for NaN
    fine &= _mm256_movemask_pd(in) << (4 * h) | ~(15 << (4 * h));
    const __m128i inmask = narrow(_mm256_castpd_si256(in));
    q[h] = _mm_and_si128(_mm256_cvttpd_epi32(a), inmask);
    const __m128i ex = narrow(_mm256_srli_epi64(_mm256_castpd_si256(a), 52));
    t[h] = _mm_and_si128(_mm_max_epi32(_mm_sub_epi32(ex, _mm_set1_epi32(1022)), _mm_setzero_si128()), inmask);
    n[h] = narrow(_mm256_castpd_si256(_mm256_cmp_pd(u, _mm256_setzero_pd(), _CMP_LT_OQ)));
  }
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(mag), _mm256_setr_m128i(q[0], q[1]));
  const __m128i t16 = _mm_packs_epi32(t[0], t[1]);
  _mm_storel_epi64(reinterpret_cast<__m128i*>(top), _mm_packus_epi16(t16, t16));
  const __m128i neg16 = _mm_and_si128(_mm_packs_epi32(n[0], n[1]), _mm_set1_epi16(coding::kNeg));
  __m128i* const fp = reinterpret_cast<__m128i*>(flags);
  _mm_storeu_si128(fp, neg16);
  e += _mm_cvtsd_f64(sum) + _mm_cvtsd_f64(_mm_unpackhi_pd(sum, sum));
  ok &= fine == 0xFF;
  const __m128i o = _mm_or_si128(q[0], q[1]);
  const __m128i o2 = _mm_or_si128(o, _mm_shuffle_epi32(o, _MM_SHUFFLE(1, 0, 3, 2)));
  return static_cast<uint32_t>(_mm_cvtsi128_si32(_mm_or_si128(o2, _mm_shuffle_epi32(o2, _MM_SHUFFLE(2, 3, 0, 1)))));
}
#endif

}  // namespace

QuantiseRow8 quantise_row8_kernel(RowKernel kernel) {
  switch (kernel) {
    case RowKernel::kScalar: return quantise_row8_scalar;
#if defined(FWVR_QUANTISER_SIMD)
    case RowKernel::kSse41: return __builtin_cpu_supports("sse4.1") ? quantise_row8_sse41 : nullptr;
    case RowKernel::kAvx2: return __builtin_cpu_supports("avx2") ? quantise_row8_avx2 : nullptr;
#else
    default: return nullptr;
#endif
  }
  return nullptr;
}

RowKernel best_row_kernel() {
  static const RowKernel best = quantise_row8_kernel(RowKernel::kAvx2)    ? RowKernel::kAvx2
                                : quantise_row8_kernel(RowKernel::kSse41) ? RowKernel::kSse41
                                                                          : RowKernel::kScalar;
  return best;
}

uint32_t quantise_row_short(const float* c, int n, float c_scale, double inv, double max_u, double* absu,
                            uint32_t* mag, uint8_t* top, uint16_t* flags, double& e, bool& ok) {
  uint32_t any = 0;
  for (int i = 0; i < n; ++i) {
    const double u = static_cast<float>(c[i] * c_scale) * inv;
    const double a = std::fabs(u);
    ok &= a < max_u;
    const uint32_t q = a < max_u ? static_cast<uint32_t>(a) : 0;
    absu[i] = a;
    mag[i] = q;
    top[i] = static_cast<uint8_t>(std::bit_width(q));
    flags[i] = u < 0 ? coding::kNeg : uint16_t{0};
    e += a * a;
    any |= q;
  }
  return any;
}

namespace {

// The row loop around an 8-column kernel (inlined into each ISA's row function).
template <class Row8>
[[gnu::always_inline]] inline uint32_t quantise_row_with(Row8 row8, const float* c, int n, float c_scale, double inv,
                                                        double max_u, size_t block_stride, double* absu, uint32_t* mag,
                                                        uint8_t* top, uint16_t* flags, uint8_t* block_top,
                                                        double& error, bool& ok) {
  uint32_t all = 0;
  int c0 = 0;
  for (; c0 + 8 <= n; c0 += 8, absu += block_stride, mag += block_stride, top += block_stride, ++block_top) {
    double e = 0;
    const uint32_t any = row8(c + c0, c_scale, inv, max_u, absu, mag, top, flags + c0, e, ok);
    error += e;
    all |= any;
    *block_top = std::max<uint8_t>(*block_top, static_cast<uint8_t>(std::bit_width(any)));
  }
  if (c0 < n) {
    double e = 0;
    const uint32_t any = quantise_row_short(c + c0, n - c0, c_scale, inv, max_u, absu, mag, top, flags + c0, e, ok);
    error += e;
    all |= any;
    *block_top = std::max<uint8_t>(*block_top, static_cast<uint8_t>(std::bit_width(any)));
  }
  return all;
}

#define FWVR_ROW_ARGS                                                                                              \
  const float *c, int n, float c_scale, double inv, double max_u, size_t block_stride, double *absu, uint32_t *mag, \
      uint8_t *top, uint16_t *flags, uint8_t *block_top, double &error, bool &ok
#define FWVR_ROW_PASS c, n, c_scale, inv, max_u, block_stride, absu, mag, top, flags, block_top, error, ok

uint32_t quantise_row_scalar(FWVR_ROW_ARGS) { return quantise_row_with(quantise_row8_scalar, FWVR_ROW_PASS); }
#if defined(FWVR_QUANTISER_SIMD)
[[gnu::target("sse4.1")]] uint32_t quantise_row_sse41(FWVR_ROW_ARGS) {
  return quantise_row_with(quantise_row8_sse41, FWVR_ROW_PASS);
}
[[gnu::target("avx2")]] uint32_t quantise_row_avx2(FWVR_ROW_ARGS) {
  return quantise_row_with(quantise_row8_avx2, FWVR_ROW_PASS);
}
#endif
#undef FWVR_ROW_ARGS
#undef FWVR_ROW_PASS

}  // namespace

QuantiseRow quantise_row_kernel(RowKernel kernel) {
  if (!quantise_row8_kernel(kernel)) return nullptr;
  switch (kernel) {
    case RowKernel::kScalar: return quantise_row_scalar;
#if defined(FWVR_QUANTISER_SIMD)
    case RowKernel::kSse41: return quantise_row_sse41;
    case RowKernel::kAvx2: return quantise_row_avx2;
#else
    default: return nullptr;
#endif
  }
  return nullptr;
}

}  // namespace fwvr
