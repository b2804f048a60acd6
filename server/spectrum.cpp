#include "server/spectrum.h"

#include <immintrin.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <chrono>
#include <cmath>
#include <complex>
#include <cstring>
#include <functional>
#include <limits>
#include <mutex>
#include <thread>
#include <vector>

#include "common/error.h"
#include "common/parallel.h"
#include "common/timing.h"

namespace fwvr {

struct Spectrum::Impl {
  std::array<int, 3> dims{};     // N
  std::array<int, 3> padded{};   // P
  std::array<double, 3> spacing{};
  SpectrumOptions options;       // kernel resolved
  double sigma = 1;              // min_i P_i / N_i
  StoredSpectrum stored;
  double storage_error = 0;      // measured by encode_in_place
};

namespace {

using Clock = std::chrono::steady_clock;

int wrap(long long n, int p) {
  const long long r = n % p;
  return static_cast<int>(r < 0 ? r + p : r);
}

}  // namespace

size_t physical_memory_bytes() {
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
  if (pages <= 0 || page <= 0) return static_cast<size_t>(1) << 40;
  return static_cast<size_t>(pages) * static_cast<size_t>(page);
}

namespace {

std::string dims_text(const std::array<int, 3>& d) {
  return std::to_string(d[0]) + " x " + std::to_string(d[1]) + " x " + std::to_string(d[2]);
}

// The edge: options and volume as given by callers.
void check_input(const Volume& volume, const SpectrumOptions& options) {
  require(std::isfinite(options.pad) && options.pad >= 0,
          "spectrum: pad must be a finite number >= 0, got " + std::to_string(options.pad));
  check_kernel(options.kernel);
  require(options.kernel.width <= StoredSpectrum::kMaxKernelWidth, "spectrum: kernel wider than supported");
  const auto& N = volume.dims;
  require(N[0] > 0 && N[1] > 0 && N[2] > 0,
          "spectrum: volume '" + volume.name + "' is empty (" + dims_text(N) + ")");
  for (double s : volume.spacing)
    require(std::isfinite(s) && s > 0, "spectrum: voxel spacing must be finite and > 0");
}

// After the size checks, so an oversized request names its padded size.
void check_voxel_count(const Volume& volume) {
  require(volume.data.size() == volume.voxel_count(),
          "spectrum: volume '" + volume.name + "' holds " + std::to_string(volume.data.size()) +
              " values, its dimensions need " + std::to_string(volume.voxel_count()));
}

// Size checks before any allocation: element indices are int (the gather's
// offset tables), and the peak (the in-place FFT array, which two-byte
// storage is encoded into, in place) must fit in 3/4 of physical memory.
void check_memory(const std::array<int, 3>& P) {
  const int px = P[0], py = P[1], pz = P[2];
  const size_t stored_count = static_cast<size_t>(StoredSpectrum::row_length(px)) * py * pz;
  require(stored_count < static_cast<size_t>(std::numeric_limits<int>::max()),
          "spectrum: padded size " + dims_text(P) + " has too many elements for 32-bit offsets");
  const size_t peak = stored_count * sizeof(cfloat);
  const size_t limit = physical_memory_bytes() / 4 * 3;
  require(peak <= limit, "spectrum: padded size " + dims_text(P) + " needs " + std::to_string(peak >> 20) +
                             " MiB, over the limit of " + std::to_string(limit >> 20) + " MiB");
}

// Source index of padded index x along an axis of N voxels padded to P
// (voxel i sits at centred index c = i - N/2, c in [-N/2, N - N/2), i.e. at
// x = c mod P), -1 where the padded grid holds zeros. For P = N (pad 0) and
// even N, x = P/2 holds c = -N/2 (a test of the signed index c in
// (-P/2, P/2] would drop that plane).
int source_index(int x, int n, int p) {
  const int i = static_cast<int>((static_cast<long long>(x) + n / 2) % p);
  return i < n ? i : -1;
}

// Per-axis spatial weight w_a(x) at padded index x, t = (centred index) / P,
// over the volume's support (the weight of a voxel that exists); empty
// when the kernel needs none (unit weight).
std::array<std::vector<float>, 3> axis_weights(const KernelSpec& kernel, const std::array<int, 3>& N,
                                               const std::array<int, 3>& P) {
  const KernelSpec plain{KernelType::kTricubic, 4, false};
  std::array<std::vector<float>, 3> w;
  if (same_spatial_weight(kernel, plain)) return w;
  for (int a = 0; a < 3; ++a) {
    w[a].resize(P[a]);
    for (int x = 0; x < P[a]; ++x) {
      const int i = source_index(x, N[a], P[a]);
      w[a][x] = i >= 0 ? static_cast<float>(spatial_weight(kernel, double(i - N[a] / 2) / P[a])) : 0.f;
    }
  }
  return w;
}

// Runs body(i, scratch) for every i in [0, n), indices handed out one at a
// time from a shared counter (planes cost unequal work: empty ones only a
// memset), on up to `threads` threads; each thread gets its own `scratch`
// of scratch_elements elements (FFTW-aligned, allocated once per thread).
void for_each_index(int n, int threads, size_t scratch_elements,
                    const std::function<void(int, cfloat* scratch)>& body) {
  std::atomic<int> next{0};
  const int workers = std::clamp(threads, 1, std::max(n, 1));
  parallel_for(0, workers, [&](int, int) {
    AlignedVector<cfloat> scratch(scratch_elements);
    for (int i; (i = next.fetch_add(1, std::memory_order_relaxed)) < n;) body(i, scratch.data());
  }, workers);
}

// Pass B's slab buffers are column-major: element (kx, kz) of a slab at
// buf[kx depth + kz], so each z transform is contiguous (FFTW's contiguous
// many-plan took 44 us a slab at P = 320, its buffered plan for columns
// at a row stride 89 us: it copies them out and back in pairs). The depth
// is P_z rounded up to whole 64-byte lines, an odd number of them, so that
// the transposing copies' walk across columns visits every L1 set. (In the
// array the z stride is a plane, P_y row elements: at P = 320 that is
// 110 x 4 KiB, a column's 320 elements in one L1 set and, in 2 MiB pages,
// 8 of the L2's sets: in place, the z transforms ran from memory.)
int slab_depth(int pz) {
  int d = (pz + 7) / 8 * 8;
  if ((d / 8) % 2 == 0) d += 8;
  return d;
}

// The 3-D r2c of step 4 axis by axis, pruned to where the input is nonzero
// and fused with steps 1-3 and 5 so that each pass over the array does all
// it can while a plane or slab is in cache. The array has the stored layout:
// rows (z, y) of `row` elements, x = 0 at element L (floats 2 row and 2 L),
// the r2c in place (real row in the bytes of its complex output).
//   pass A (per z-plane, on a zero array): a plane whose z holds no voxel
//     is left zero (its pages touched; the z-transforms read its zeros);
//     otherwise the rows that hold voxels are written (pad, centre, weight)
//     and r2c-transformed along x while in L1, the others stay zero (their
//     transform), then the plane is c2c-transformed along y (the plane,
//     P_y row elements, is L2-sized at P = 320).
//   pass B (per pair of y-slabs ky, -ky): each slab's P_z rows copied
//     into a column-major buffer (slab_depth), c2c along z there, and
//     copied back with each row's ghost columns from its mirrored row
//     (-kz, -ky), which lies in the other slab's buffer, measuring on the
//     way the component range two-byte storage needs (its encoding, step 5,
//     is a third pass: encode_in_place).
// Against FFTW's 3-D r2c on the whole padded grid this skips the x
// transforms of the (1 - (N/P)^2) zero rows and the y transforms of the
// (1 - N/P) zero planes, and walks the array twice instead of the pad's
// pass plus the FFT's passes plus the ghost pass. The sums are FFTW's 1-D
// ones in another grouping than its 3-D plan's: equal to float rounding.
struct PrunedR2c {
  FftPlan x, y, z;
  PrunedR2c(const std::array<int, 3>& P, int row, FftEffort effort)
      : x(FftPlan::r2c_1d_in_place(P[0], effort)),
        y(FftPlan::c2c_1d_many_in_place(P[1], P[0] / 2 + 1, row, 1, -1, effort)),
        z(FftPlan::c2c_1d_many_in_place(P[2], P[0] / 2 + 1, 1, slab_depth(P[2]), -1, effort)) {}
};

// Pass A: steps 1-3 (pad, centre: voxel (i, j, k) -> ((i - Nx/2) mod Px,
// ...), weight: value f w_x w_y w_z, formed as f (w_y w_z w_x)) and the
// x and y transforms, on an array that is zero (HugeFill::kZero): only the
// voxels are written; every page is first touched here by a write (the
// zero rows and planes by touch_pages), in parallel.
void pad_transform_xy(const Volume& volume, const std::array<std::vector<float>, 3>& w, const std::array<int, 3>& P,
                      int row, const PrunedR2c& fft, cfloat* grid, int threads) {
  const auto& N = volume.dims;
  const int px = P[0], py = P[1], pz = P[2];
  const int L = StoredSpectrum::kGhostLeft;
  const int hx = N[0] / 2, right = N[0] - hx;
  const bool weighted = !w[0].empty();
  const size_t plane = static_cast<size_t>(py) * row;
  for_each_index(pz, threads, 0, [&](int z, cfloat*) {
    cfloat* pl = grid + z * plane;
    const int k = source_index(z, N[2], pz);
    if (k < 0) {
      touch_pages(pl, sizeof(cfloat) * plane);  // zero already (HugeFill::kZero)
      return;
    }
    for (int y = 0; y < py; ++y) {
      cfloat* line = pl + static_cast<size_t>(y) * row;
      const int j = source_index(y, N[1], py);
      if (j < 0) {
        touch_pages(line, sizeof(cfloat) * row);
        continue;
      }
      float* r = reinterpret_cast<float*>(line) + 2 * L;
      const float* src = volume.data.data() + volume.index(0, j, k);
      // i in [hx, Nx) -> i - hx; zeros (already); i in [0, hx) -> px - hx + i.
      if (!weighted) {
        std::memcpy(r, src + hx, sizeof(float) * right);
        std::memcpy(r + px - hx, src, sizeof(float) * hx);
      } else {
        const float wyz = w[1][y] * w[2][z];
        const float* wx = w[0].data();
        for (int x = 0; x < right; ++x) r[x] = src[hx + x] * (wyz * wx[x]);
        for (int x = px - hx; x < px; ++x) r[x] = src[x - (px - hx)] * (wyz * wx[x]);
      }
      fft.x.execute_r2c(r, line + L);
    }
    fft.y.execute_c2c(pl + L, pl + L);
  });
}

// GCC 12's avx512fintrin.h initialises its "undefined" pass-through
// operands from themselves, which -Wmaybe-uninitialized reports at -O3.
#pragma GCC diagnostic push
#if !defined(__clang__)  // a GCC-only warning group (clang, the sanitizer build, has no such warning)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#pragma GCC diagnostic ignored "-Wuninitialized"
constexpr int kNearest = _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC;  // explicit rounding: never fused

// [lo, hi] over every component the store will hold: the r2c half's real
// and imaginary parts, and -im (the ghost columns hold conjugates), of the
// n elements from `c`, merged into lo, hi; and sum |c|^2 in double, added
// to sum2. SSE over 2 elements: min and max are exact in any order (for
// finite values), the sum of squares is grouped by lane.
void extend_range_sse(const cfloat* c, int n, float& lo, float& hi, double& sum2) {
  const float* f = reinterpret_cast<const float*>(c);
  const __m128 im_sign = _mm_castsi128_ps(_mm_set_epi32(std::numeric_limits<int>::min(), 0,
                                                        std::numeric_limits<int>::min(), 0));  // lanes re, im, re, im
  __m128 vlo = _mm_set1_ps(lo), vhi = _mm_set1_ps(hi);
  __m128d acc = _mm_setzero_pd();
  int x = 0;
  for (; x + 2 <= n; x += 2) {
    const __m128 v = _mm_loadu_ps(f + 2 * x);
    const __m128 a = _mm_andnot_ps(im_sign, v);  // re, |im|
    vhi = _mm_max_ps(vhi, a);
    vlo = _mm_min_ps(vlo, _mm_or_ps(a, im_sign));  // re, -|im|
    const __m128d d0 = _mm_cvtps_pd(v), d1 = _mm_cvtps_pd(_mm_movehl_ps(v, v));
    acc = _mm_add_pd(acc, _mm_add_pd(_mm_mul_pd(d0, d0), _mm_mul_pd(d1, d1)));
  }
  alignas(16) float l4[4], h4[4];
  _mm_store_ps(l4, vlo);
  _mm_store_ps(h4, vhi);
  alignas(16) double s2[2];
  _mm_store_pd(s2, acc);
  lo = std::min({l4[0], l4[1], l4[2], l4[3]});
  hi = std::max({h4[0], h4[1], h4[2], h4[3]});
  double sum = s2[0] + s2[1];
  for (; x < n; ++x) {
    const float re = c[x].real(), im = std::abs(c[x].imag());
    lo = std::min({lo, re, -im});
    hi = std::max({hi, re, im});
    sum += std::norm(std::complex<double>(c[x]));
  }
  sum2 += sum;
}

// The same, 8 elements a step by AVX-512 (the sum of squares grouped by
// 8 lanes, then the SSE loop for the last 0-7 elements).
[[gnu::target("avx512f")]] void extend_range_avx512(const cfloat* c, int n, float& lo, float& hi, double& sum2) {
  const float* f = reinterpret_cast<const float*>(c);
  const __m512i im_sign = _mm512_set1_epi64(static_cast<long long>(0x8000000000000000ull));  // the im lanes
  __m512 vlo = _mm512_set1_ps(lo), vhi = _mm512_set1_ps(hi);
  __m512d acc = _mm512_setzero_pd();
  int x = 0;
  for (; x + 8 <= n; x += 8) {
    const __m512 v = _mm512_loadu_ps(f + 2 * x);
    const __m512 a = _mm512_castsi512_ps(_mm512_andnot_si512(im_sign, _mm512_castps_si512(v)));  // re, |im|
    vhi = _mm512_max_ps(vhi, a);
    vlo = _mm512_min_ps(vlo, _mm512_castsi512_ps(_mm512_or_si512(_mm512_castps_si512(a), im_sign)));  // re, -|im|
    const __m512d d0 = _mm512_cvtps_pd(_mm256_loadu_ps(f + 2 * x)), d1 = _mm512_cvtps_pd(_mm256_loadu_ps(f + 2 * x + 8));
    acc = _mm512_add_round_pd(acc, _mm512_add_round_pd(_mm512_mul_round_pd(d0, d0, kNearest),
                                                       _mm512_mul_round_pd(d1, d1, kNearest), kNearest),
                              kNearest);
  }
  lo = _mm512_reduce_min_ps(vlo);
  hi = _mm512_reduce_max_ps(vhi);
  alignas(64) double s8[8];
  _mm512_store_pd(s8, acc);
  sum2 += ((s8[0] + s8[1]) + (s8[2] + s8[3])) + ((s8[4] + s8[5]) + (s8[6] + s8[7]));
  extend_range_sse(c + x, n - x, lo, hi, sum2);
}

#pragma GCC diagnostic pop

void extend_range(const cfloat* c, int n, float& lo, float& hi, double& sum2) {
  static const bool avx512 = __builtin_cpu_supports("avx512f");
  if (avx512) extend_range_avx512(c, n, lo, hi, sum2);
  else extend_range_sse(c, n, lo, hi, sum2);
}

// What pass B measures for two-byte storage: the component range and
// sum |F|^2 over the full spectrum (interior kx counted twice: they stand
// for F(k) and F(-k); kx = 0 and, even P_x, kx = P_x/2 once).
struct SpectrumRange {
  float lo = 0, hi = 0;
  double norm2 = 0;
};

bool cpu_has_avx() {
  static const bool has = __builtin_cpu_supports("avx");
  return has;
}

// d[j d_step + i] = s[i s_step + j] for i, j < 4 (steps in elements): one
// 4 x 4 tile of complex floats transposed, as doubles, in registers.
[[gnu::target("avx")]] inline void transpose_tile_avx(const cfloat* s, size_t s_step, cfloat* d, size_t d_step) {
  const double* sd = reinterpret_cast<const double*>(s);
  double* dd = reinterpret_cast<double*>(d);
  const __m256d r0 = _mm256_loadu_pd(sd), r1 = _mm256_loadu_pd(sd + s_step), r2 = _mm256_loadu_pd(sd + 2 * s_step),
                r3 = _mm256_loadu_pd(sd + 3 * s_step);
  const __m256d t0 = _mm256_unpacklo_pd(r0, r1), t1 = _mm256_unpackhi_pd(r0, r1);  // a0 b0 a2 b2, a1 b1 a3 b3
  const __m256d t2 = _mm256_unpacklo_pd(r2, r3), t3 = _mm256_unpackhi_pd(r2, r3);
  _mm256_storeu_pd(dd, _mm256_permute2f128_pd(t0, t2, 0x20));
  _mm256_storeu_pd(dd + d_step, _mm256_permute2f128_pd(t1, t3, 0x20));
  _mm256_storeu_pd(dd + 2 * d_step, _mm256_permute2f128_pd(t0, t2, 0x31));
  _mm256_storeu_pd(dd + 3 * d_step, _mm256_permute2f128_pd(t1, t3, 0x31));
}

// d[j d_step + i] = s[i s_step + j] for i < m, j < n: m rows of s
// transposed into m columns of d, by 4 x 4 tiles (AVX) where whole.
[[gnu::target("avx")]] void transpose_block_avx(const cfloat* s, size_t s_step, cfloat* d, size_t d_step, int m,
                                                int n) {
  int i = 0;
  for (; i + 4 <= m; i += 4) {
    int j = 0;
    for (; j + 4 <= n; j += 4) transpose_tile_avx(s + i * s_step + j, s_step, d + j * d_step + i, d_step);
    for (; j < n; ++j)
      for (int t = i; t < i + 4; ++t) d[j * d_step + t] = s[t * s_step + j];
  }
  for (; i < m; ++i)
    for (int j = 0; j < n; ++j) d[j * d_step + i] = s[i * s_step + j];
}

void transpose_block(const cfloat* s, size_t s_step, cfloat* d, size_t d_step, int m, int n, bool avx) {
  if (avx) return transpose_block_avx(s, s_step, d, d_step, m, n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < m; ++i) d[j * d_step + i] = s[i * s_step + j];
}

// Row (ky, kz) of the finished float array, `src` at its kx = 0, ghost
// columns included (they are conjugates in float, so each ghost gets the
// bits encode(conj F) gives), encoded into `stored`. Returns what the
// encoding lost there, sum |decode(encode(F)) - F|^2 with the interior kx
// counted twice (they stand for F(k) and F(-k)) and kx = 0 and, even P_x,
// kx = P_x/2 once (SpectrumRange's norm2 counts the same way).
double encode_row_counted(StoredSpectrum& stored, const cfloat* src, int row, int px, int ky, int kz) {
  const int L = StoredSpectrum::kGhostLeft, hw = px / 2 + 1;
  const size_t e = stored.element(0, ky, kz);
  stored.encode_row(e - L, src - L, L);
  const double row_lost = stored.encode_row(e, src, hw);
  stored.encode_row(e + hw, src + hw, row - L - hw);
  auto err = [&](int kx) {
    return std::norm(std::complex<double>(stored.decode(e + kx)) - std::complex<double>(src[kx]));
  };
  return 2 * row_lost - err(0) - (px % 2 == 0 ? err(hw - 1) : 0.0);
}

// Pass B: the z transforms, the ghost columns (step 5's symmetric part:
// F(-g) and F(P_x/2 + g) from Hermitian symmetry, in the FFT's array) and,
// when `range` is set, the component range of the interior. Ghosts that wrap
// back into [0, P_x/2] (only for tiny P_x) are left for fill_wrapped_ghosts.
// A slab (P_z rows of P_x/2 + 1 elements, 450 KB at P = 320) is transformed
// in a per-thread buffer: the pair's two buffers stay in L2 from the copy in
// to the copy back, which reads and writes every row once, in order.
// norm2 is summed per ky pair and the pairs added in order (independent
// of threads).
void transform_z_and_ghosts(const std::array<int, 3>& P, int row, const PrunedR2c& fft, cfloat* grid, int threads,
                            SpectrumRange* range) {
  const int px = P[0], py = P[1], pz = P[2];
  const int L = StoredSpectrum::kGhostLeft, hw = px / 2 + 1;
  const int right_ghosts = row - L - hw;
  const bool mirrored_ghosts = px / 2 + std::max(L, right_ghosts) < px;
  const int depth = slab_depth(pz);
  const size_t slab = static_cast<size_t>(hw) * depth;
  auto row_at = [&](int kz, int ky) { return grid + (static_cast<size_t>(kz) * py + ky) * row + L; };
  std::mutex mu;
  float lo_all = std::numeric_limits<float>::max(), hi_all = -lo_all;
  std::vector<double> pair_norm2(py / 2 + 1, 0.0);
  const size_t zstep = static_cast<size_t>(py) * row;  // from row (kz, ky) to (kz + 1, ky)
  const bool avx = cpu_has_avx();
  // Work items: ky in [0, P_y/2] with its mirror P_y - ky (ky = 0 and, even
  // P_y, P_y/2 are their own). The copies go by 4 rows kz at a time, across
  // all columns: full rows of the array, a 32-byte part of each buffer
  // column (its lines stay in L1 for the next 4 rows).
  for_each_index(py / 2 + 1, threads, 2 * slab, [&](int y, cfloat* buffers) {
    const int slabs[2] = {y, (py - y) % py};
    const int n_slabs = slabs[1] == y ? 1 : 2;
    for (int s = 0; s < n_slabs; ++s) {
      cfloat* buf = buffers + s * slab;
      for (int kz0 = 0; kz0 < pz; kz0 += 4)  // buf[x depth + kz] = row(kz)[x]
        transpose_block(row_at(kz0, slabs[s]), zstep, buf + kz0, depth, std::min(4, pz - kz0), hw, avx);
      fft.z.execute_c2c(buf, buf);
    }
    float lo = std::numeric_limits<float>::max(), hi = -lo;
    double norm2 = 0;
    for (int s = 0; s < n_slabs; ++s) {
      const int ky = slabs[s];
      const cfloat* buf = buffers + s * slab;
      const cfloat* mirror_buf = buffers + (n_slabs - 1 - s) * slab;  // slab -ky
      for (int kz0 = 0; kz0 < pz; kz0 += 4) {
        const int kn = std::min(4, pz - kz0);
        transpose_block(buf + kz0, depth, row_at(kz0, ky), zstep, hw, kn, avx);  // row(kz)[x] = buf[x depth + kz]
        for (int i = 0; i < kn; ++i) {
          cfloat* own = row_at(kz0 + i, ky);
          if (mirrored_ghosts) {
            // F(-g) = conj F(g, -ky, -kz), F(P_x/2 + g) = conj F(P_x - P_x/2 - g, -ky, -kz).
            const cfloat* mirror = mirror_buf + (pz - kz0 - i) % pz;  // column kx at mirror[kx depth]
            for (int g = 1; g <= L; ++g) own[-g] = std::conj(mirror[static_cast<size_t>(g) * depth]);
            for (int g = 1; g <= right_ghosts; ++g)
              own[px / 2 + g] = std::conj(mirror[static_cast<size_t>(px - px / 2 - g) * depth]);
          }
          if (range) {
            double row_norm2 = 0;
            extend_range(own, hw, lo, hi, row_norm2);
            norm2 += 2 * row_norm2 - std::norm(std::complex<double>(own[0])) -
                     (px % 2 == 0 ? std::norm(std::complex<double>(own[hw - 1])) : 0.0);
          }
        }
      }
    }
    if (range) {
      pair_norm2[y] = norm2;
      std::lock_guard<std::mutex> lock(mu);
      lo_all = std::min(lo_all, lo);
      hi_all = std::max(hi_all, hi);
    }
  });
  if (range) {
    double norm2_all = 0;
    for (double n2 : pair_norm2) norm2_all += n2;
    *range = {lo_all, hi_all, norm2_all};
  }
}

// The ghost columns of tiny P_x (some wrap back into [0, P_x/2]), from the
// interior of the finished transform, which nothing here writes.
void fill_wrapped_ghosts(const std::array<int, 3>& P, int row, cfloat* grid) {
  const int px = P[0], py = P[1], pz = P[2];
  const int L = StoredSpectrum::kGhostLeft, hw = px / 2 + 1;
  const int right_ghosts = row - L - hw;
  if (px / 2 + std::max(L, right_ghosts) < px) return;  // pass B filled them
  auto full = [&](int kx, int ky, int kz) -> cfloat {  // F at any index, from the r2c half
    kx = wrap(kx, px);
    ky = wrap(ky, py);
    kz = wrap(kz, pz);
    if (kx <= px / 2) return grid[(static_cast<size_t>(kz) * py + ky) * row + L + kx];
    return std::conj(grid[(static_cast<size_t>((pz - kz) % pz) * py + (py - ky) % py) * row + L + (px - kx)]);
  };
  for (int kz = 0; kz < pz; ++kz)
    for (int ky = 0; ky < py; ++ky) {
      cfloat* own = grid + (static_cast<size_t>(kz) * py + ky) * row + L;
      for (int g = 1; g <= L; ++g) own[-g] = full(-g, ky, kz);
      for (int g = 1; g <= right_ghosts; ++g) own[px / 2 + g] = full(px / 2 + g, ky, kz);
    }
}

// bytes (a multiple of 16) from src to dst (16-byte aligned) by
// non-temporal stores: the destination lines were read long before (a row
// half the array back), and a normal store would read each line in again
// before overwriting all of it. The caller fences (_mm_sfence) before it
// publishes the writes.
void stream_copy(void* dst, const void* src, size_t bytes) {
  assert(reinterpret_cast<uintptr_t>(dst) % 16 == 0 && bytes % 16 == 0);
  auto* d = static_cast<__m128i*>(dst);
  const auto* s = static_cast<const __m128i*>(src);
  for (size_t i = 0; i < bytes / 16; ++i) _mm_stream_si128(d + i, _mm_loadu_si128(s + i));
}

// Step 5 for two-byte storage, in place: every row of the finished float
// array (ghosts included) encoded by encode_row_counted, the result in the
// same memory (StoredSpectrum's in-place constructor): element e's floats
// at bytes [8e, 8e + 8), its two-byte components to [4e, 4e + 4). Returns
// what the encoding lost, sqrt(sum |decode(encode(F)) - F|^2 / norm2) over
// the full spectrum, norm2 = sum |F|^2 counted the same way
// (SpectrumRange); the sum is taken per chunk and the chunks added in
// order, so it does not depend on threads.
//
// A row is copied out (memcpy) into a per-thread float buffer, encoded into
// a one-row StoredSpectrum of the same map (the same storage and [lo, hi]:
// the same scale and offset, so the same bits and error as encoding into
// the store itself), and that row copied to its place by stream_copy. The
// encode kernels never see overlapping source and destination, and every
// access to the shared memory is a byte copy (no float load can be moved
// past a two-byte store to the same bytes by type-based aliasing).
//
// Order. Row r (r = kz P_y + ky, of `row` elements, a multiple of 4) holds
// float bytes [8 r row, 8 (r + 1) row) and its encoding goes to bytes
// [4 r row, 4 (r + 1) row), inside row floor(r / 2)'s floats. Rows go in
// chunks of kChunk consecutive rows, claimed in increasing order; a thread
// takes its chunk's rows in increasing order, each copied out before it is
// written. Claim: when chunk c = rows [a, b) writes row r's encoding, row
// s = floor(r / 2) has been copied out. If s >= a, s is in the chunk: s <= r,
// and the thread copied s before writing r (s = r only for r = 0, copied
// just before). If s < a, s lies in a chunk c' < c holding rows of
// [floor(a / 2), floor((b - 1) / 2)]; before its first write, chunk c waits
// until every such c' has set done[c'] (release, after its last copy and a
// store fence; the waiter's acquire load orders those copies before its
// writes). Each byte has one writer (the destinations are disjoint), so no
// other write reaches a row before its copy either. Progress: a chunk waits
// only for lower chunks, each claimed earlier by a body that runs it to the
// end before claiming another, so the lowest unfinished chunk never waits
// (also when parallel_for runs the bodies one after another). After chunk
// 1 (which waits for chunk 0), chunk c waits for chunks near c / 2: with
// 2 threads, hardly ever.
double encode_in_place(cfloat* grid, int row, const std::array<int, 3>& P, const SpectrumRange& range,
                       const StoredSpectrum& stored, int threads) {
  constexpr int kChunk = 32;  // rows: 45 KB of floats at P = 320
  const int px = P[0];
  const int L = StoredSpectrum::kGhostLeft;
  const int rows = P[1] * P[2];
  const int chunks = (rows + kChunk - 1) / kChunk;
  const size_t out_bytes = StoredSpectrum::element_bytes(stored.storage()) * row;
  assert(stored.values() == static_cast<const void*>(grid) && row % 4 == 0);
  std::unique_ptr<std::atomic<bool>[]> done(new std::atomic<bool>[chunks]);
  for (int c = 0; c < chunks; ++c) done[c].store(false, std::memory_order_relaxed);
  std::vector<double> chunk_lost(chunks, 0.0);
  std::atomic<int> next{0};
  const int workers = std::clamp(threads, 1, chunks);
  char* bytes = reinterpret_cast<char*>(grid);
  parallel_for(0, workers, [&](int, int) {
    AlignedVector<cfloat> buffer(row);
    StoredSpectrum one_row({px, 1, 1}, stored.storage(), range.lo, range.hi);
    assert(one_row.scale() == stored.scale() && one_row.offset() == stored.offset());
    const void* encoded = one_row.values();  // the row at element 0, as (kx, ky, kz) = (-L, 0, 0)
    for (int c; (c = next.fetch_add(1, std::memory_order_relaxed)) < chunks;) {
      const int a = c * kChunk, b = std::min(rows, a + kChunk);
      if (a > 0) {
        const int first = a / 2, last = std::min((b - 1) / 2, a - 1);  // source rows below the chunk
        for (int w = first / kChunk; w <= last / kChunk; ++w)
          while (!done[w].load(std::memory_order_acquire)) std::this_thread::yield();
      }
      double lost = 0;
      for (int r = a; r < b; ++r) {
        std::memcpy(buffer.data(), bytes + sizeof(cfloat) * row * r, sizeof(cfloat) * row);
        lost += encode_row_counted(one_row, buffer.data() + L, row, px, 0, 0);
        stream_copy(bytes + out_bytes * r, encoded, out_bytes);
      }
      chunk_lost[c] = lost;
      _mm_sfence();  // the streamed rows before the flag (and before parallel_for's end)
      done[c].store(true, std::memory_order_release);
    }
  }, workers);
  double lost = 0;
  for (double l : chunk_lost) lost += l;
  return range.norm2 > 0 ? std::sqrt(lost / range.norm2) : 0.0;
}

}  // namespace

// P_i = next_fast_size(ceil((1 + pad) N_i)); the 1e-9 keeps 1.2 * 20 at 24
// despite binary rounding of 1.2.
std::array<int, 3> padded_dims_for(const std::array<int, 3>& N, double pad) {
  constexpr double kMaxLength = 1 << 16;
  std::array<int, 3> P{};
  for (int a = 0; a < 3; ++a) {
    const double want = std::ceil((1 + pad) * N[a] - 1e-9);
    require(want <= kMaxLength, "spectrum: padded length " + std::to_string(want) + " along axis " +
                                    std::to_string(a) + " exceeds " + std::to_string(int(kMaxLength)));
    P[a] = next_fast_size(static_cast<int>(want));
  }
  return P;
}

size_t spectrum_stored_bytes(const std::array<int, 3>& P, SpectrumStorage storage) {
  return static_cast<size_t>(StoredSpectrum::row_length(P[0])) * P[1] * P[2] *
         StoredSpectrum::element_bytes(storage);
}

Spectrum::Spectrum(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Spectrum::Spectrum(Spectrum&&) noexcept = default;
Spectrum& Spectrum::operator=(Spectrum&&) noexcept = default;
Spectrum::~Spectrum() = default;

const std::array<int, 3>& Spectrum::volume_dims() const { return impl_->dims; }
const std::array<int, 3>& Spectrum::padded_dims() const { return impl_->padded; }
const std::array<double, 3>& Spectrum::spacing() const { return impl_->spacing; }
double Spectrum::voxel_volume() const { return impl_->spacing[0] * impl_->spacing[1] * impl_->spacing[2]; }
const SpectrumOptions& Spectrum::options() const { return impl_->options; }
const StoredSpectrum& Spectrum::stored() const { return impl_->stored; }
double Spectrum::oversampling() const { return impl_->sigma; }
double Spectrum::storage_error() const { return impl_->storage_error; }

bool Spectrum::supports(const KernelSpec& kernel) const {
  try {
    check_kernel(kernel);
  } catch (const Error&) {
    return false;
  }
  return kernel.width <= StoredSpectrum::kMaxKernelWidth &&
         same_spatial_weight(resolve(kernel), impl_->options.kernel);
}

SliceKernel Spectrum::slice_kernel(const KernelSpec& kernel) const {
  std::optional<SliceKernel> k = try_slice_kernel(kernel);
  require(k.has_value(), "slice extraction: kernel " + kernel_name(kernel) +
                             " is not supported by a spectrum built for " + kernel_name(impl_->options.kernel) +
                             " (its spatial weight or width differs)");
  return *std::move(k);
}

std::optional<SliceKernel> Spectrum::try_slice_kernel(const KernelSpec& kernel) const {
  if (!supports(kernel)) return std::nullopt;
  return SliceKernel(*this, resolve(kernel));
}

KernelSpec Spectrum::resolve(KernelSpec kernel) const {
  if (kernel.oversampling <= 0) kernel.oversampling = impl_->sigma;
  return kernel;
}

size_t Spectrum::bytes_held() const { return impl_->stored.bytes_held(); }

cfloat Spectrum::at(int kx, int ky, int kz) const {
  const Impl& m = *impl_;
  const int px = m.padded[0], py = m.padded[1], pz = m.padded[2];
  kx = wrap(kx, px);
  ky = wrap(ky, py);
  kz = wrap(kz, pz);
  if (kx <= px / 2) return m.stored.decode(m.stored.element(kx, ky, kz));
  return std::conj(m.stored.decode(m.stored.element(px - kx, (py - ky) % py, (pz - kz) % pz)));
}

// Everything but the values: padded dims, sigma, the kernel resolved.
std::unique_ptr<Spectrum::Impl> Spectrum::describe(const std::array<int, 3>& dims, const std::array<double, 3>& spacing,
                                         const SpectrumOptions& options) {
  auto m = std::make_unique<Spectrum::Impl>();
  m->dims = dims;
  m->spacing = spacing;
  m->padded = padded_dims_for(dims, options.pad);
  check_memory(m->padded);
  m->sigma = 1e300;
  for (int a = 0; a < 3; ++a) m->sigma = std::min(m->sigma, double(m->padded[a]) / m->dims[a]);
  m->options = options;
  m->options.progress = nullptr;  // only the build reports; the caller's callback need not outlive it
  if (m->options.kernel.oversampling <= 0) m->options.kernel.oversampling = m->sigma;
  return m;
}

Spectrum Spectrum::from_stored(const std::array<int, 3>& volume_dims, const std::array<double, 3>& spacing,
                               const SpectrumOptions& options, float scale, float offset,
                               std::shared_ptr<const void> owner, const void* values, size_t value_bytes,
                               double storage_error) {
  Volume shape;  // the checks of build(), on the dims and spacing alone
  shape.dims = volume_dims;
  shape.spacing = spacing;
  check_input(shape, options);
  require(std::isfinite(scale) && std::isfinite(offset) && scale > 0, "spectrum: bad storage scale or offset");
  auto m = describe(volume_dims, spacing, options);
  const auto& P = m->padded;
  const size_t row_len = StoredSpectrum::row_length(P[0]);
  const size_t want = row_len * P[1] * P[2] * StoredSpectrum::element_bytes(options.storage);
  require(value_bytes == want, "spectrum: " + std::to_string(value_bytes) + " value bytes, the padded size " +
                                   dims_text(P) + " needs " + std::to_string(want));
  require(std::isfinite(storage_error) && storage_error >= 0, "spectrum: bad storage error");
  m->stored = StoredSpectrum(P, options.storage, scale, offset, std::move(owner), values);
  m->storage_error = storage_error;
  return Spectrum(std::move(m));
}

Spectrum Spectrum::build(const Volume& volume, const SpectrumOptions& options, SpectrumBuildStats* stats) {
  check_input(volume, options);
  auto m = describe(volume.dims, volume.spacing, options);
  check_voxel_count(volume);

  const auto& P = m->padded;
  const int row = StoredSpectrum::row_length(P[0]);
  const size_t elements = static_cast<size_t>(row) * P[1] * P[2];
  const int threads = options.threads > 0 ? options.threads : default_thread_count();
  SpectrumBuildStats st;
  auto step = [&](const char* name) {
    if (options.progress) options.progress(name);
  };

  // Plan first (on sparse scratch mappings, not our array). With a wisdom
  // file the plans are read from it when it holds them for these sizes and
  // effort, and the file is rewritten after.
  step("plan");
  if (!options.fft_wisdom.empty()) init_fft(options.fft_wisdom);
  const PrunedR2c fft(P, row, options.effort);
  if (!options.fft_wisdom.empty()) save_fft_wisdom();

  // Steps 1-3 and the x, y transforms (pass A) into the FFT's array, which
  // has the stored layout; its allocation and first touch are in this step.
  step("pad");
  auto t0 = Clock::now();
  HugeArray<float> array(2 * elements, HugeFill::kZero);
  cfloat* grid = reinterpret_cast<cfloat*>(array.data());
  pad_transform_xy(volume, axis_weights(m->options.kernel, m->dims, P), P, row, fft, grid, threads);
  st.pad_ms = ms_since(t0);

  // Step 4's z transforms with the ghost columns (pass B), and for
  // two-byte storage the component range its map needs.
  step("fft");
  t0 = Clock::now();
  const bool as_float = options.storage == SpectrumStorage::kFloat32;
  SpectrumRange range;
  transform_z_and_ghosts(P, row, fft, grid, threads, as_float ? nullptr : &range);
  st.fft_ms = ms_since(t0);

  // Step 5: float keeps the FFT's array; two-byte storage is encoded into
  // its lower half, ghosts and all (encode_in_place), and the upper half
  // goes back to the kernel. Half takes the measured range like int16,
  // not a bound known before pass B: encoding each row in pass B into a
  // separate store (2a7d2f1, scale from sum |f w|) cost the store's first
  // touch (3-250 ms for 68 MB at 256^3, with huge pages that had to be
  // compacted) and 68 MB more peak memory; in three interleaved runs here
  // (2026-12-25, load 4-5.6) pass B plus the store took 0.59, 0.65, 0.67
  // of the bare r2c in place against 0.85, 0.73, 0.43 fused
  // (docs/results/preprocessing_inplace_2026-12-25e/fused_vs_inplace).
  step("store");
  t0 = Clock::now();
  fill_wrapped_ghosts(P, row, grid);
  if (as_float) {
    m->stored = StoredSpectrum(P, std::move(array));
  } else {
    m->stored = StoredSpectrum(P, options.storage, range.lo, range.hi, std::move(array));
    m->storage_error = encode_in_place(grid, row, P, range, m->stored, threads);
    m->stored.release_float_tail();
  }
  st.store_ms = ms_since(t0);
  if (stats) *stats = st;
  return Spectrum(std::move(m));
}

}  // namespace fwvr
