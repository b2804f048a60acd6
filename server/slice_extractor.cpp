#include "server/slice_extractor.h"

#include <immintrin.h>
#include <cpuid.h>

#include <sched.h>
#include <time.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <thread>
#include <type_traits>
#include <vector>

#include "common/error.h"
#include "common/parallel.h"

namespace fwvr {
namespace {

using v4f = float __attribute__((vector_size(16)));
using v4u = uint32_t __attribute__((vector_size(16)));
using v4s = int16_t __attribute__((vector_size(8)));
using v4h = uint16_t __attribute__((vector_size(8)));

constexpr int kGhostLeft = StoredSpectrum::kGhostLeft;
constexpr int kTile = 16;
constexpr int kMaxDegree = 12;  // the largest D instantiated in pick()

// Everything a sample needs, hoisted out of the loops.
struct Context {
  RawView raw;
  double px = 0, py = 0, pz = 0, ipx = 0, ipy = 0, ipz = 0;
  double half_width = 0;
  // TapPolynomials' coefficients, each degree's W taps padded with zeros to
  // 8: coef8[d][j], so that one 8-lane vector per axis evaluates all taps.
  alignas(32) float coef8[kMaxDegree + 1][8] = {};
  int degree = 0;
  // Band limit (SliceRequest::band_limit): samples with |kappa_i| > half_cell[i]
  // in any axis are zero and never gathered.
  bool band_limit = false;
  double half_cell[3] = {0, 0, 0};
};

Context make_context(const SliceKernel& kernel) {
  const Spectrum& s = kernel.spectrum();
  Context c;
  c.raw = s.stored().raw();
  c.px = s.padded_dims()[0];
  c.py = s.padded_dims()[1];
  c.pz = s.padded_dims()[2];
  c.ipx = 1.0 / c.px;
  c.ipy = 1.0 / c.py;
  c.ipz = 1.0 / c.pz;
  const TapPolynomials& poly = kernel.taps();
  c.half_width = 0.5 * poly.width;
  require(poly.degree <= kMaxDegree && poly.width <= 8, "slice extraction: tap polynomial beyond degree 12 or width 8");
  for (int d = 0; d <= poly.degree; ++d)
    for (int j = 0; j < poly.width; ++j) c.coef8[d][j] = poly.coef[static_cast<size_t>(d) * poly.width + j];
  c.degree = poly.degree;
  return c;
}

// Tap positions and weights of one sample (kappa already mirrored to kx >= 0).
// The gathers read whole vectors of x taps from x0 on (up to 8 elements,
// inside the row's ghosts, see server/spectrum_storage.h); the weights
// beyond W are zero.
template <int W>
struct alignas(32) Taps {
  float wx2[16];  // x weights, each twice (re, im lanes): w0 w0 w1 w1 ...; zero beyond W
  float wy[8], wz[8];
  int x0;         // stored column of the first x tap
  int yo[W], zo[W];  // row offsets of the y and z taps
  bool mirrored;  // result is conj(F(-kappa))
  bool outside;   // beyond the band limit: the sample is zero
};

// Tap weights of the three axes at once: Horner of degree D in
// z = 2 delta - 1 (TapPolynomials), on one vector of all W taps per axis
// (4 lanes for W <= 4, else 8; the padding lanes stay 0). The operations per
// tap are those of TapPolynomials::evaluate, a multiply then an add (the
// project's baseline ISA has no FMA to contract them into), so the weights
// are bit-identical to it; the three chains are independent and overlap.
// (std::conditional: GCC drops a vector_size attribute whose size depends on
// an alias template's parameter.)
using v8f = float __attribute__((vector_size(32)));
template <int W>
using TapVec = std::conditional_t<(W <= 4), v4f, v8f>;
static_assert(sizeof(TapVec<4>) == 16 && sizeof(TapVec<5>) == 32);

template <int W, int D>
inline void eval_taps3(const Context& c, float dx, float dy, float dz, TapVec<W>& wx, TapVec<W>& wy, TapVec<W>& wz) {
  using V = TapVec<W>;
  const float zx = 2.f * dx - 1.f, zy = 2.f * dy - 1.f, zz = 2.f * dz - 1.f;
  V k;
  std::memcpy(&k, c.coef8[D], sizeof k);
  wx = wy = wz = k;
  for (int d = D - 1; d >= 0; --d) {
    std::memcpy(&k, c.coef8[d], sizeof k);
    wx = wx * zx + k;
    wy = wy * zy + k;
    wz = wz * zz + k;
  }
}

// Wraps kappa (x into [-P_x/2, P_x/2), mirrored to kx >= 0 by F(k) = conj(F(-k)),
// y and z into [0, P)), then tap n0 = floor(kappa - W/2) + 1 and weights.
template <int W, int D>
inline void prepare(const Context& c, double kx, double ky, double kz, Taps<W>& t) {
  kx -= c.px * std::floor(kx * c.ipx + 0.5);
  t.mirrored = kx < 0;
  if (t.mirrored) {
    kx = -kx;
    ky = -ky;
    kz = -kz;
  }
  ky -= c.py * std::floor(ky * c.ipy);
  kz -= c.pz * std::floor(kz * c.ipz);
  const double ax = kx - c.half_width, ay = ky - c.half_width, az = kz - c.half_width;
  const double fx = std::floor(ax), fy = std::floor(ay), fz = std::floor(az);
  TapVec<W> wx, wy, wz;
  eval_taps3<W, D>(c, static_cast<float>(ax - fx), static_cast<float>(ay - fy), static_cast<float>(az - fz), wx,
                   wy, wz);
  // Lanes beyond W are 0 (zero coefficients), as the gathers need.
  float wxs[8] = {};
  std::memcpy(wxs, &wx, sizeof wx);
  std::memcpy(t.wy, &wy, sizeof wy);
  std::memcpy(t.wz, &wz, sizeof wz);
  if constexpr (sizeof(wx) < sizeof(t.wy)) {
    std::memset(t.wy + 4, 0, sizeof(float) * 4);
    std::memset(t.wz + 4, 0, sizeof(float) * 4);
  }
  for (int j = 0; j < 8; ++j) t.wx2[2 * j] = t.wx2[2 * j + 1] = wxs[j];
  t.x0 = static_cast<int>(fx) + 1 + kGhostLeft;
  const int* yo = c.raw.y_offset + static_cast<int>(fy) + 1;
  const int* zo = c.raw.z_offset + static_cast<int>(fz) + 1;
  for (int j = 0; j < W; ++j) {
    t.yo[j] = yo[j];
    t.zo[j] = zo[j];
  }
}

// Taps of the samples m1 in [c0, c1) of one plane row, kappa = k0 + m1 a.
// One body for both gathers, compiled twice: for the baseline ISA (the
// portable gather) and for AVX2 without FMA (the AVX2 gather: 8-lane Horner
// steps in one instruction each). Neither may fuse a multiply-add (no "fma"
// target, and never inlined into the AVX2 gather, which has it), so tap
// positions and weights are bit-identical on both paths.
template <int W, int D>
[[gnu::always_inline]] inline void prepare_row_body(const Context& c, const double* k0, const double* a, int c0,
                                                    int c1, Taps<W>* taps) {
  for (int m1 = c0; m1 < c1; ++m1) {
    Taps<W>& t = taps[m1 - c0];
    const double kx = k0[0] + m1 * a[0], ky = k0[1] + m1 * a[1], kz = k0[2] + m1 * a[2];
    t.outside = c.band_limit && (std::abs(kx) > c.half_cell[0] || std::abs(ky) > c.half_cell[1] ||
                                 std::abs(kz) > c.half_cell[2]);
    if (!t.outside) prepare<W, D>(c, kx, ky, kz, t);
  }
}

template <int W, int D>
[[gnu::noinline]] void prepare_row(const Context& c, const double* k0, const double* a, int c0, int c1,
                                   Taps<W>* taps) {
  prepare_row_body<W, D>(c, k0, a, c0, c1, taps);
}

template <int W, int D>
[[gnu::noinline, gnu::target("avx2")]] void prepare_row_avx2(const Context& c, const double* k0, const double* a,
                                                              int c0, int c1, Taps<W>* taps) {
  prepare_row_body<W, D>(c, k0, a, c0, c1, taps);
}

// The decoding map (server/spectrum_storage.h) on a sum of raw values:
// sum w (raw scale + offset) = scale sum w raw + offset sum w, and
// sum w = (sum wx)(sum wy)(sum wz). Conjugated for mirrored samples.
// finish_sum takes the weight sum w_sum = sum w from the caller (int16
// only; the AVX2 gather forms it in vector registers), finish forms it here.
template <SpectrumStorage S>
inline cfloat finish_sum(const Context& c, bool mirrored, float re, float im, float w_sum) {
  if constexpr (S == SpectrumStorage::kInt16) {
    const float o = c.raw.offset * w_sum;
    re = re * c.raw.scale + o;
    im = im * c.raw.scale + o;
  } else if constexpr (S == SpectrumStorage::kHalf) {
    re *= c.raw.scale;
    im *= c.raw.scale;
  }
  return mirrored ? cfloat(re, -im) : cfloat(re, im);
}

template <int W, SpectrumStorage S>
inline cfloat finish(const Context& c, const Taps<W>& t, float re, float im) {
  float w_sum = 0;
  if constexpr (S == SpectrumStorage::kInt16) {
    float sx = 0, sy = 0, sz = 0;
    for (int j = 0; j < W; ++j) {
      sx += t.wx2[2 * j];
      sy += t.wy[j];
      sz += t.wz[j];
    }
    w_sum = sx * sy * sz;
  }
  return finish_sum<S>(c, t.mirrored, re, im, w_sum);
}

template <SpectrumStorage S>
constexpr size_t kElementBytes = S == SpectrumStorage::kFloat32 ? sizeof(cfloat) : 4;

// Asks for the cache lines of a prepared sample's W^2 tap rows. Rows of up
// to 32 bytes get one prefetch,
// of their first byte, though from W = 2 on a row may cross a 64-byte line
// (kb6 in int16 / half, 24 bytes: 5 of 16 start positions). Prefetching the
// last byte's line as well (measured 2026-12-25): +9.5 M instructions per
// kb6 int16 256^3 -> 512^2 view (86.9 -> 96.4 M, callgrind), thread-CPU
// times within this VM's noise either way, so not done.
template <int W, SpectrumStorage S>
inline void prefetch(const Context& c, const Taps<W>& t) {
  constexpr size_t kBytes = kElementBytes<S>;
  const char* base = static_cast<const char*>(c.raw.data);
  for (int iz = 0; iz < W; ++iz)
    for (int iy = 0; iy < W; ++iy) {
      const char* p = base + (static_cast<size_t>(t.zo[iz]) + t.yo[iy] + t.x0) * kBytes;
      __builtin_prefetch(p);
      if constexpr (W * kBytes > 32) __builtin_prefetch(p + W * kBytes - 1);
    }
}

// The reference gather: GCC vector extensions, two complex taps per
// 4-float vector, row = sum_x wx F, then sum_y wy row, then sum_z wz.
struct PortableGather {
  // Two elements (4 components) from element e as floats. Half by bit
  // moves: magnitude bits << 13 give the float 2^-112 |h| (exact for normals
  // and subnormals), sign to bit 31; the caller folds 2^112 into the weights.
  template <SpectrumStorage S>
  static v4f load2(const void* data, size_t e) {
    v4f v;
    if constexpr (S == SpectrumStorage::kFloat32) {
      std::memcpy(&v, static_cast<const float*>(data) + 2 * e, sizeof v);
    } else if constexpr (S == SpectrumStorage::kInt16) {
      v4s q;
      std::memcpy(&q, static_cast<const int16_t*>(data) + 2 * e, sizeof q);
      v = __builtin_convertvector(q, v4f);
    } else {
      v4h h;
      std::memcpy(&h, static_cast<const uint16_t*>(data) + 2 * e, sizeof h);
      const v4u u = __builtin_convertvector(h, v4u);
      const v4u bits = ((u & 0x7fffu) << 13) | ((u & 0x8000u) << 16);
      std::memcpy(&v, &bits, sizeof v);
    }
    return v;
  }

  template <int W, SpectrumStorage S>
  static cfloat gather(const Context& c, const Taps<W>& t) {
    constexpr int kPairs = (W + 1) / 2;  // odd W: one zero-weight tap, a ghost read
    constexpr float kHalfFix = S == SpectrumStorage::kHalf ? 0x1p112f : 1.f;
    v4f wv[kPairs];
    for (int p = 0; p < kPairs; ++p) {
      const float a = t.wx2[4 * p] * kHalfFix, b = t.wx2[4 * p + 2] * kHalfFix;
      wv[p] = v4f{a, a, b, b};
    }
    v4f acc = {0, 0, 0, 0};
    for (int iz = 0; iz < W; ++iz) {
      v4f accz = {0, 0, 0, 0};
      const size_t bz = static_cast<size_t>(t.zo[iz]) + t.x0;
      for (int iy = 0; iy < W; ++iy) {
        const size_t e = bz + t.yo[iy];
        v4f row = wv[0] * load2<S>(c.raw.data, e);
        for (int p = 1; p < kPairs; ++p) row += wv[p] * load2<S>(c.raw.data, e + 2 * p);
        accz += t.wy[iy] * row;
      }
      acc += t.wz[iz] * accz;
    }
    return finish<W, S>(c, t, acc[0] + acc[2], acc[1] + acc[3]);
  }
};

#define FWVR_AVX2 gnu::target("avx2,fma,f16c")

// The AVX2 gather: a row's x taps are loaded 4 complex (8 floats) at a time
// (int16 widened by vpmovsxwd + vcvtdq2ps, half by vcvtph2ps, both exact),
// summed over y with the broadcast y weight (one FMA per load), then over z;
// the x weights multiply the z sum once, and a horizontal add of the complex
// lanes gives the sample. W <= 2: one 4-float vector per row; W 5..6: a
// 4-element and a 2-element load (float; int16 and half load the 2-element
// tails of two rows into one vector, gather_packed_tails).
template <int W, SpectrumStorage S>
constexpr bool kPackTails = (W == 5 || W == 6) && S != SpectrumStorage::kFloat32;

struct Avx2Gather {
  template <SpectrumStorage S>
  [[FWVR_AVX2]] static inline __m256 load4(const void* data, size_t e) {
    if constexpr (S == SpectrumStorage::kFloat32) {
      return _mm256_loadu_ps(static_cast<const float*>(data) + 2 * e);
    } else if constexpr (S == SpectrumStorage::kInt16) {
      const __m128i q = _mm_loadu_si128(reinterpret_cast<const __m128i*>(static_cast<const int16_t*>(data) + 2 * e));
      return _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(q));
    } else {
      const __m128i h = _mm_loadu_si128(reinterpret_cast<const __m128i*>(static_cast<const uint16_t*>(data) + 2 * e));
      return _mm256_cvtph_ps(h);
    }
  }
  template <SpectrumStorage S>
  [[FWVR_AVX2]] static inline __m128 load2(const void* data, size_t e) {
    if constexpr (S == SpectrumStorage::kFloat32) {
      return _mm_loadu_ps(static_cast<const float*>(data) + 2 * e);
    } else if constexpr (S == SpectrumStorage::kInt16) {
      const __m128i q = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(static_cast<const int16_t*>(data) + 2 * e));
      return _mm_cvtepi32_ps(_mm_cvtepi16_epi32(q));
    } else {
      const __m128i h = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(static_cast<const uint16_t*>(data) + 2 * e));
      return _mm_cvtph_ps(h);
    }
  }

  template <int W, SpectrumStorage S>
  [[FWVR_AVX2]] static inline cfloat gather(const Context& c, const Taps<W>& t) {
    const void* d = c.raw.data;
    __m128 sum;
    if constexpr (W <= 2) {
      __m128 acc = _mm_setzero_ps();
      for (int iz = 0; iz < W; ++iz) {
        const size_t bz = static_cast<size_t>(t.zo[iz]) + t.x0;
        __m128 z = _mm_setzero_ps();
        for (int iy = 0; iy < W; ++iy) z = _mm_fmadd_ps(_mm_set1_ps(t.wy[iy]), load2<S>(d, bz + t.yo[iy]), z);
        acc = _mm_fmadd_ps(_mm_set1_ps(t.wz[iz]), z, acc);
      }
      sum = _mm_mul_ps(acc, _mm_load_ps(t.wx2));
    } else if constexpr (kPackTails<W, S>) {
      sum = gather_packed_tails<W, S>(d, t);
    } else {
      constexpr int kHi = W <= 4 ? 0 : W <= 6 ? 2 : 4;  // elements in the second load
      __m256 wy[W];
      for (int iy = 0; iy < W; ++iy) wy[iy] = _mm256_set1_ps(t.wy[iy]);
      __m256 lo = _mm256_setzero_ps(), hi = _mm256_setzero_ps();
      __m128 hi2 = _mm_setzero_ps();
      for (int iz = 0; iz < W; ++iz) {
        const size_t bz = static_cast<size_t>(t.zo[iz]) + t.x0;
        __m256 zl = _mm256_setzero_ps(), zh = _mm256_setzero_ps();
        __m128 zh2 = _mm_setzero_ps();
        for (int iy = 0; iy < W; ++iy) {
          const size_t e = bz + t.yo[iy];
          zl = _mm256_fmadd_ps(wy[iy], load4<S>(d, e), zl);
          if constexpr (kHi == 4) zh = _mm256_fmadd_ps(wy[iy], load4<S>(d, e + 4), zh);
          if constexpr (kHi == 2) zh2 = _mm_fmadd_ps(_mm256_castps256_ps128(wy[iy]), load2<S>(d, e + 4), zh2);
        }
        const __m256 wz = _mm256_set1_ps(t.wz[iz]);
        lo = _mm256_fmadd_ps(wz, zl, lo);
        if constexpr (kHi == 4) hi = _mm256_fmadd_ps(wz, zh, hi);
        if constexpr (kHi == 2) hi2 = _mm_fmadd_ps(_mm256_castps256_ps128(wz), zh2, hi2);
      }
      __m256 v = _mm256_mul_ps(lo, _mm256_load_ps(t.wx2));
      if constexpr (kHi == 4) v = _mm256_fmadd_ps(hi, _mm256_load_ps(t.wx2 + 8), v);
      sum = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
      if constexpr (kHi == 2) sum = _mm_fmadd_ps(hi2, _mm_load_ps(t.wx2 + 8), sum);
    }
    // (re_a, im_a, re_b, im_b) -> re_a + re_b, im_a + im_b.
    sum = _mm_add_ps(sum, _mm_movehl_ps(sum, sum));
    alignas(16) float out[4];
    _mm_store_ps(out, sum);
    if constexpr (S == SpectrumStorage::kInt16)
      return finish_sum<S>(c, t.mirrored, out[0], out[1], weight_sum(t));
    else
      return finish<W, S>(c, t, out[0], out[1]);
  }

  // sum w = (sum wx)(sum wy)(sum wz), the three sums in one register (8
  // vector instructions for finish()'s 3 W scalar adds): the lanes beyond W
  // are 0 and wx2 holds each x weight twice. The sums' order differs from
  // finish(): float rounding, the same on every thread.
  template <int W>
  [[FWVR_AVX2]] static inline float weight_sum(const Taps<W>& t) {
    const __m256 x2 = _mm256_add_ps(_mm256_load_ps(t.wx2), _mm256_load_ps(t.wx2 + 8));
    const __m256 y = _mm256_load_ps(t.wy), z = _mm256_load_ps(t.wz);
    // hadd pairs within 128-bit lanes: (x2 x2 y y | x2 x2 y y), (z z z z | z z z z).
    const __m256 xy = _mm256_hadd_ps(x2, y), zz = _mm256_hadd_ps(z, z);
    const __m256 q = _mm256_hadd_ps(xy, zz);  // (x2 y z z | x2 y z z), partial sums of each half
    const __m128 s = _mm_add_ps(_mm256_castps256_ps128(q), _mm256_extractf128_ps(q, 1));
    alignas(16) float v[4];
    _mm_store_ps(v, s);
    return 0.5f * v[0] * v[1] * v[2];
  }

  // 8 two-byte components (4 elements) as floats.
  template <SpectrumStorage S>
  [[FWVR_AVX2]] static inline __m256 widen8(__m128i v) {
    if constexpr (S == SpectrumStorage::kInt16)
      return _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(v));
    else
      return _mm256_cvtph_ps(v);
  }

  // W 5..6 in int16 or half: each row is a 4-element load and a 2-element
  // tail. The tails of rows iy and iy + 1 (8 bytes each) go into one 16-byte
  // register (vmovq, vmovhps), converted by one 8-lane vpmovsxwd +
  // vcvtdq2ps (half: vcvtph2ps) and summed by one FMA with
  // (wy[iy] x 4 | wy[iy + 1] x 4): for int16 5 instructions a pair of rows
  // instead of 6 (a 4-lane widen, convert and FMA each), 54 conversions of
  // 8 lanes per kb6 sample instead of 36 of 8 and 36 of 4; for half 2 of
  // the 4 are loads instead of conversions. An odd W leaves one tail for a
  // 4-lane load. Returns the four x-weighted sums (re_a, im_a, re_b, im_b)
  // as the other paths. callgrind, one kb6 256^3 -> 512^2 view: int16
  // 91.3 -> 86.9 M instructions with weight_sum(), half 90.2 -> 87.4 M.
  // (Float gains nothing: its loads fold into the FMAs.)
  template <int W, SpectrumStorage S>
  [[FWVR_AVX2]] static inline __m128 gather_packed_tails(const void* d, const Taps<W>& t) {
    constexpr int kPairs = W / 2;
    const auto* q = static_cast<const uint16_t*>(d);  // int16 or binary16 bits
    __m256 wy[W], wyp[kPairs];
    for (int iy = 0; iy < W; ++iy) wy[iy] = _mm256_set1_ps(t.wy[iy]);
    {
      const __m256 wyv = _mm256_load_ps(t.wy);
      for (int p = 0; p < kPairs; ++p)
        wyp[p] = _mm256_permutevar8x32_ps(wyv, _mm256_setr_epi32(2 * p, 2 * p, 2 * p, 2 * p, 2 * p + 1, 2 * p + 1,
                                                                  2 * p + 1, 2 * p + 1));
    }
    __m256 lo = _mm256_setzero_ps(), hi = _mm256_setzero_ps();
    __m128 hi1 = _mm_setzero_ps();
    for (int iz = 0; iz < W; ++iz) {
      const size_t bz = static_cast<size_t>(t.zo[iz]) + t.x0;
      __m256 zl = _mm256_setzero_ps(), zh = _mm256_setzero_ps();
      for (int iy = 0; iy < W; ++iy) zl = _mm256_fmadd_ps(wy[iy], load4<S>(d, bz + t.yo[iy]), zl);
      for (int p = 0; p < kPairs; ++p) {
        const uint16_t* a = q + 2 * (bz + t.yo[2 * p] + 4);
        const uint16_t* b = q + 2 * (bz + t.yo[2 * p + 1] + 4);
        const __m128i ab = _mm_castpd_si128(
            _mm_loadh_pd(_mm_castsi128_pd(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(a))),
                         reinterpret_cast<const double*>(b)));
        zh = _mm256_fmadd_ps(wyp[p], widen8<S>(ab), zh);
      }
      const __m256 wz = _mm256_set1_ps(t.wz[iz]);
      lo = _mm256_fmadd_ps(wz, zl, lo);
      hi = _mm256_fmadd_ps(wz, zh, hi);
      if constexpr (W % 2 == 1) {
        const __m128 z1 = _mm_mul_ps(_mm256_castps256_ps128(wy[W - 1]), load2<S>(d, bz + t.yo[W - 1] + 4));
        hi1 = _mm_fmadd_ps(_mm256_castps256_ps128(wz), z1, hi1);
      }
    }
    // The tails' two halves (even rows | odd rows) are the same two elements.
    __m128 tails = _mm_add_ps(_mm256_castps256_ps128(hi), _mm256_extractf128_ps(hi, 1));
    if constexpr (W % 2 == 1) tails = _mm_add_ps(tails, hi1);
    const __m256 v = _mm256_mul_ps(lo, _mm256_load_ps(t.wx2));
    const __m128 sum = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    return _mm_fmadd_ps(tails, _mm_load_ps(t.wx2 + 8), sum);
  }
};

// Where the samples S(m1, m2) of the half plane go (m1 in [0, M/2],
// m2 in [-M/2, M/2]): straight into A_0's rows as (sx sy sz / s^2)
// (-1)^(m1 + m2) S, row k2 = m2 mod M, for m1 < M/2 and |m2| < M/2; the
// samples that A_0 holds only as averages of two (the Nyquist row from
// m2 = -M/2 and +M/2, the Nyquist column m1 = M/2) go unscaled to small
// side arrays that extract_slice combines after the walk.
struct SliceOut {
  int M = 0;
  float scale = 0;
  cfloat* a0 = nullptr;      // HalfSpectrum data, rows of M/2 + 1
  cfloat* col = nullptr;     // col[m2 + M/2] = S(M/2, m2), M + 1 entries
  cfloat* bottom = nullptr;  // bottom[m1] = S(m1, -M/2), m1 < M/2
  cfloat* top = nullptr;     // top[m1] = S(m1, +M/2), m1 < M/2

  // The samples m1 in [c0, c0 + n) of plane row r = m2 + M/2.
  void put(int r, int c0, int n, const cfloat* s) const {
    const int h = M / 2;
    const int n_in = std::min(n, h - c0);  // those with m1 < M/2
    if (n_in < n) col[r] = s[n - 1];       // a block ends at the last column
    if (r == 0 || r == M) {
      std::copy(s, s + n_in, (r == 0 ? bottom : top) + c0);
      return;
    }
    const int k2 = r < h ? r + h : r - h;  // (m2 + M) mod M
    cfloat* row = a0 + static_cast<size_t>(k2) * (h + 1) + c0;
    // (-1)^(m1 + m2) = (-1)^(m1 + k2), as M is even.
    const float first = (c0 + k2) & 1 ? -scale : scale;
    for (int i = 0; i < n_in; ++i) row[i] = (i & 1 ? -first : first) * s[i];
  }
};

// The work of one view: the half plane's tile rows (kTile plane rows each,
// row index ty, the centre row m2 = 0 in tile row `centre`), each cut into
// spans of about kSpanTiles column tiles; a unit is one span of one tile
// row. Two queues of units: side 0 the tile rows [centre, tile_rows), side
// 1 the rows [0, centre), each indexed k = d spans + s by the distance d
// from the centre and the span s (in reverse order on odd d, and the tiles
// of a span then walked backwards too: a serpentine, so a unit starts
// beside the one before it). A thread takes from the front of its own side
// (the k-th thread to join takes side k mod 2), so its units stay next to
// the ones it has just sampled (one shared counter from the centre
// outwards did that only while the threads kept pace); once its side is
// empty it takes from the back of the other side. Units are short so that
// the threads end together: ~30 us for cubic at 512^2 on this VM, where a
// tile row took 130 us and the last tile row left one thread alone for up
// to that long. Each queue is [lo, hi) in one 64-bit atomic: the front
// takes lo, the back hi - 1. (callgrind, one cubic 256^3 -> 512^2 view on
// one thread: 36.2 M instructions against 35.9 M for tile rows from the
// counter, the same 93 k misses of a 1 MiB last-level cache.)
class TileQueue {
 public:
  struct Unit {
    int ty = 0, t0 = 0, t1 = 0;  // tile row, column tiles [t0, t1)
    bool reverse = false;        // walk the tiles from t1 - 1 down to t0
    int side = 0, index = 0;     // the queue and the index k it came from
  };

  TileQueue(int tile_rows, int centre, int col_tiles)
      : centre_(centre), col_tiles_(col_tiles), spans_(std::max(1, (col_tiles + kSpanTiles / 2) / kSpanTiles)) {
    q_[0].store(pack(0, (tile_rows - centre) * spans_), std::memory_order_relaxed);
    q_[1].store(pack(0, centre * spans_), std::memory_order_relaxed);
  }

  int units() const { return static_cast<int>(hi(q_[0].load()) + hi(q_[1].load())); }  // before any take

  bool next(int side, Unit& u) {
    for (int pass = 0; pass < 2; ++pass) {
      const int sd = side ^ pass;
      uint64_t cur = q_[sd].load(std::memory_order_relaxed);
      for (;;) {
        const uint32_t l = lo(cur), h = hi(cur);
        if (l >= h) break;
        const bool front = pass == 0;
        const uint64_t nv = front ? pack(l + 1, h) : pack(l, h - 1);
        if (q_[sd].compare_exchange_weak(cur, nv, std::memory_order_relaxed)) {
          unit(sd, static_cast<int>(front ? l : h - 1), u);
          return true;
        }
      }
    }
    return false;
  }

 private:
  static constexpr int kSpanTiles = 4;
  static uint64_t pack(uint32_t l, uint32_t h) { return uint64_t{h} << 32 | l; }
  static uint32_t lo(uint64_t v) { return static_cast<uint32_t>(v); }
  static uint32_t hi(uint64_t v) { return static_cast<uint32_t>(v >> 32); }

  void unit(int sd, int k, Unit& u) const {
    const int d = k / spans_;
    int sp = k % spans_;
    u.reverse = d & 1;
    if (u.reverse) sp = spans_ - 1 - sp;
    u.side = sd;
    u.index = k;
    u.ty = sd == 0 ? centre_ + d : centre_ - 1 - d;
    u.t0 = col_tiles_ * sp / spans_;
    u.t1 = col_tiles_ * (sp + 1) / spans_;
  }

  const int centre_, col_tiles_, spans_;
  std::atomic<uint64_t> q_[2];
};

// One thread's access to the queue: its side, and with a profile the log of
// the units it takes (SliceProfile::Thread::unit_log).
struct UnitTaker {
  TileQueue& queue;
  int side = 0;
  std::vector<SliceProfile::Thread::Unit>* log = nullptr;
  std::chrono::steady_clock::time_point t_call{};

  bool next(TileQueue::Unit& u) {
    if (!queue.next(side, u)) return false;
    if (log)
      log->push_back({u.side, u.index,
                      std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t_call).count()});
    return true;
  }
};

// Samples the units that `side` takes from the queue into out (SliceOut);
// kappa = m1 a + m2 b. Software pipeline over blocks (one plane row of a
// tile, <= kTile samples), across units: the taps of block j are prepared
// and their rows prefetched while block j - 1 is gathered, so the cache
// misses of a block overlap the arithmetic of the previous one.
// Returns the number of units it took.
template <int W, int D, SpectrumStorage S, class Gather>
inline int walk_tiles(const Context& c, int M, const double* a, const double* b, UnitTaker& queue,
                      const SliceOut& out) {
  const int cols = M / 2 + 1, rows = M + 1;
  Taps<W> taps[2][kTile];
  cfloat samples[kTile];
  int pending_r = 0, pending_c0 = 0, pending_n = 0, slot = 0;
  auto flush = [&](const Taps<W>* prev) {
    for (int i = 0; i < pending_n; ++i)
      samples[i] = prev[i].outside ? cfloat(0.f, 0.f) : Gather::template gather<W, S>(c, prev[i]);
    out.put(pending_r, pending_c0, pending_n, samples);
  };
  int units = 0;
  for (TileQueue::Unit u; queue.next(u); ++units) {
    const int r0 = u.ty * kTile, r1 = std::min(rows, r0 + kTile);
    for (int j = 0; j < u.t1 - u.t0; ++j) {
      const int c0 = (u.reverse ? u.t1 - 1 - j : u.t0 + j) * kTile, c1 = std::min(cols, c0 + kTile);
      for (int r = r0; r < r1; ++r) {
        const double m2 = r - M / 2;
        const double k0[3] = {m2 * b[0], m2 * b[1], m2 * b[2]};
        Taps<W>* next = taps[slot];
        if constexpr (std::is_same_v<Gather, PortableGather>)
          prepare_row<W, D>(c, k0, a, c0, c1, next);
        else
          prepare_row_avx2<W, D>(c, k0, a, c0, c1, next);
        for (int i = 0; i < c1 - c0; ++i)
          if (!next[i].outside) prefetch<W, S>(c, next[i]);
        if (pending_n) flush(taps[slot ^ 1]);
        pending_r = r;
        pending_c0 = c0;
        pending_n = c1 - c0;
        slot ^= 1;
      }
    }
  }
  if (pending_n) flush(taps[slot ^ 1]);
  return units;
}

template <int W, int D, SpectrumStorage S>
int tiles_portable(const Context& c, int M, const double* a, const double* b, UnitTaker& queue,
                   const SliceOut& out) {
  return walk_tiles<W, D, S, PortableGather>(c, M, a, b, queue, out);
}

// flatten: the walk and the gather inlined here, compiled for AVX2
// (prepare_row stays a call: noinline).
template <int W, int D, SpectrumStorage S>
[[FWVR_AVX2, gnu::flatten]] int tiles_avx2(const Context& c, int M, const double* a, const double* b,
                                           UnitTaker& queue, const SliceOut& out) {
  return walk_tiles<W, D, S, Avx2Gather>(c, M, a, b, queue, out);
}

template <int W, int D, SpectrumStorage S>
cfloat sample_portable(const Context& c, const double* kappa) {
  Taps<W> t;
  const double zero[3] = {0, 0, 0};
  prepare_row<W, D>(c, kappa, zero, 0, 1, &t);
  return PortableGather::gather<W, S>(c, t);
}

template <int W, int D, SpectrumStorage S>
[[FWVR_AVX2, gnu::flatten]] cfloat sample_avx2(const Context& c, const double* kappa) {
  Taps<W> t;
  const double zero[3] = {0, 0, 0};
  prepare_row_avx2<W, D>(c, kappa, zero, 0, 1, &t);
  return Avx2Gather::gather<W, S>(c, t);
}

#undef FWVR_AVX2

using TileFn = int (*)(const Context&, int, const double*, const double*, UnitTaker&, const SliceOut&);
using SampleFn = cfloat (*)(const Context&, const double*);

bool cpu_has_avx2() {
  static const bool has = [] {
    __builtin_cpu_init();
    // F16C from CPUID leaf 1 (ECX bit 29): clang 14's __builtin_cpu_supports
    // does not know "f16c" (the fuzz build, tests/fuzz/).
    unsigned a = 0, b = 0, c = 0, d = 0;
    const bool f16c = __get_cpuid(1, &a, &b, &c, &d) && (c & bit_F16C);
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && f16c;
  }();
  return has;
}

bool use_avx2(GatherPath path) {
  switch (path) {
    case GatherPath::kAuto: return cpu_has_avx2();
    case GatherPath::kPortable: return false;
    case GatherPath::kAvx2:
      require(cpu_has_avx2(), "slice extraction: the AVX2 gather needs a CPU with AVX2, FMA and F16C");
      return true;
  }
  return false;
}

// Instantiations by (width, polynomial degree), see make_tap_polynomials.
template <SpectrumStorage S>
void pick(int w, int degree, bool avx2, TileFn& tf, SampleFn& sf) {
#define FWVR_PICK(W, D)                                               \
  if (w == W && degree == D) {                                        \
    tf = avx2 ? tiles_avx2<W, D, S> : tiles_portable<W, D, S>;        \
    sf = avx2 ? sample_avx2<W, D, S> : sample_portable<W, D, S>;      \
    return;                                                           \
  }
  FWVR_PICK(1, 0) FWVR_PICK(2, 1) FWVR_PICK(4, 3) FWVR_PICK(4, 8) FWVR_PICK(5, 9) FWVR_PICK(6, 10)
  FWVR_PICK(7, 11) FWVR_PICK(8, 12)
#undef FWVR_PICK
  assert(false && "no gather instantiated for this kernel width and degree");
}

void pick(const SliceKernel& kernel, GatherPath path, TileFn& tf, SampleFn& sf) {
  const bool avx2 = use_avx2(path);
  const TapPolynomials& poly = kernel.taps();
  switch (kernel.spectrum().stored().storage()) {
    case SpectrumStorage::kFloat32: pick<SpectrumStorage::kFloat32>(poly.width, poly.degree, avx2, tf, sf); return;
    case SpectrumStorage::kInt16: pick<SpectrumStorage::kInt16>(poly.width, poly.degree, avx2, tf, sf); return;
    case SpectrumStorage::kHalf: pick<SpectrumStorage::kHalf>(poly.width, poly.degree, avx2, tf, sf); return;
  }
}

double thread_cpu_us() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec * 1e6 + t.tv_nsec * 1e-3;
}

}  // namespace

bool gather_available(GatherPath path) { return path != GatherPath::kAvx2 || cpu_has_avx2(); }

cfloat sample_spectrum(const Spectrum& spectrum, const KernelSpec& kernel, double kx, double ky, double kz,
                       GatherPath gather) {
  const SliceKernel k = spectrum.slice_kernel(kernel);
  require(std::isfinite(kx) && std::isfinite(ky) && std::isfinite(kz), "sample_spectrum: index must be finite");
  const Context c = make_context(k);
  TileFn tf = nullptr;
  SampleFn sf = nullptr;
  pick(k, gather, tf, sf);
  const double kappa[3] = {kx, ky, kz};
  return sf(c, kappa);
}

HalfSpectrum extract_slice(const Spectrum& spectrum, const SliceRequest& request, int threads) {
  return extract_slice(spectrum.slice_kernel(request.kernel), request, threads);
}

HalfSpectrum extract_slice(const SliceKernel& kernel, const SliceRequest& request, int threads) {
  const Spectrum& spectrum = kernel.spectrum();
  const int M = request.size;
  require(M >= 2 && M % 2 == 0, "slice extraction: image size M must be even and >= 2, got " +
                                    std::to_string(M));
  require(M <= (1 << 15), "slice extraction: image size M = " + std::to_string(M) + " is over 32768");
  require(std::isfinite(request.pixel) && request.pixel > 0,
          "slice extraction: pixel size must be finite and > 0, got " + std::to_string(request.pixel));
  const Vec3 u = request.basis.u, v = request.basis.v;
  require(std::isfinite(norm(u)) && std::isfinite(norm(v)) && std::abs(norm(u) - 1) < 1e-6 &&
              std::abs(norm(v) - 1) < 1e-6 && std::abs(dot(u, v)) < 1e-6,
          "slice extraction: view basis u, v must be orthonormal (use make_view_basis)");

  using Clock = std::chrono::steady_clock;
  const Clock::time_point t_call = Clock::now();
  auto us_since_call = [&] { return std::chrono::duration<double, std::micro>(Clock::now() - t_call).count(); };

  Context c = make_context(kernel);
  TileFn tf = nullptr;
  SampleFn sf = nullptr;
  pick(kernel, request.gather, tf, sf);
  // The 1e-9 relative slack keeps the Nyquist planes of grid-aligned slices inside.
  c.band_limit = request.band_limit;
  for (int i = 0; i < 3; ++i) c.half_cell[i] = 0.5 * spectrum.padded_dims()[i] * (1 + 1e-9);

  // kappa_i = P_i s_i (m1 u_i + m2 v_i) / (M s) = m1 a_i + m2 b_i.
  const auto& P = spectrum.padded_dims();
  const auto& sp = spectrum.spacing();
  double a[3], b[3];
  for (int i = 0; i < 3; ++i) {
    const double f = P[i] * sp[i] / (M * request.pixel);
    a[i] = f * u[i];
    b[i] = f * v[i];
  }
  // A_0 = (sx sy sz / s^2) (-1)^(m1 + m2) S(m), written by the tile walk
  // (SliceOut: every sample, zero beyond the band limit), except the
  // Nyquist row and column, assembled below from the side arrays: every
  // element is written, so A_0 starts unset (a zero fill would be a serial
  // pass over 1 MiB at M = 512, 2 % of a two-thread cubic view).
  const int rows = M + 1, h = M / 2;
  const float scale = static_cast<float>(spectrum.voxel_volume() / (request.pixel * request.pixel));
  HalfSpectrum out(M, kUninitialized);
  std::vector<cfloat> side(static_cast<size_t>(rows) + 2 * h);
  SliceOut so;
  so.M = M;
  so.scale = scale;
  so.a0 = out.data();
  so.col = side.data();
  so.bottom = so.col + rows;
  so.top = so.bottom + h;
  // Units of the plane from two queues (TileQueue). Each sample is computed
  // by the same code whatever thread takes its unit, so the result does not
  // depend on the thread count or the order.
  TileQueue queue((rows + kTile - 1) / kTile, (M / 2) / kTile, (h + 1 + kTile - 1) / kTile);
  const int total_units = queue.units();
  const int workers = std::clamp(threads > 0 ? threads : default_thread_count(), 1, total_units);
  SliceProfile* profile = request.profile;
  if (profile) {
    profile->threads.assign(static_cast<size_t>(workers), {});
    profile->walk_begin_us = us_since_call();
  }
  const std::thread::id caller = std::this_thread::get_id();
  std::atomic<int> joined{0};
  parallel_for(0, workers, [&](int, int) {
    const int k = joined.fetch_add(1, std::memory_order_relaxed);
    UnitTaker taker{queue, k & 1};
    if (!profile) {
      tf(c, M, a, b, taker, so);
      return;
    }
    SliceProfile::Thread& t = profile->threads[static_cast<size_t>(k)];
    t.caller = std::this_thread::get_id() == caller;
    t.cpu = sched_getcpu();
    const double cpu0 = thread_cpu_us();
    if (profile->log_units) {
      t.unit_log.reserve(static_cast<size_t>(total_units));
      taker.log = &t.unit_log;
      taker.t_call = t_call;
    }
    t.start_us = us_since_call();
    t.units = tf(c, M, a, b, taker, so);
    t.end_us = us_since_call();
    t.cpu_us = thread_cpu_us() - cpu0;
  }, workers);
  if (profile) profile->walk_end_us = us_since_call();

  // The Nyquist row k2 = M/2: the average of S(m1, -M/2) and S(m1, M/2).
  // Column m1 = -M/2: average of S(M/2, m2) and S(-M/2, m2) = conj(S(M/2, -m2)).
  // The corner (-M/2, -M/2) is its own partner: the average of S(-M/2, -M/2)
  // and S(M/2, M/2), i.e. Re S(M/2, M/2), as in the full complex array.
  auto col = [&](int m2) { return so.col[m2 + h]; };
  {
    cfloat* row = out.row(h);
    for (int k1 = 0; k1 < h; ++k1) row[k1] = ((k1 + h) & 1 ? -scale : scale) * (0.5f * (so.top[k1] + so.bottom[k1]));
  }
  for (int k2 = 0; k2 < M; ++k2) {
    const int m2 = k2 < h ? k2 : k2 - M;
    const cfloat x = k2 == h ? cfloat(col(h).real(), 0.f) : 0.5f * (col(m2) + std::conj(col(-m2)));
    out.row(k2)[h] = ((h + k2) & 1 ? -scale : scale) * x;
  }
  // Column k1 = 0 is self-conjugate: S(0, m2) and S(0, -m2) were interpolated
  // separately (differences at float rounding); make them exact conjugates.
  for (int k2 = 0; k2 <= h; ++k2) {
    const int p = (M - k2) % M;
    const cfloat x = 0.5f * (out(0, k2) + std::conj(out(0, p)));
    out(0, k2) = x;
    out(0, p) = std::conj(x);
  }
  if (profile) profile->total_us = us_since_call();
  return out;
}

}  // namespace fwvr
