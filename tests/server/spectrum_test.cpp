#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <sys/mman.h>
#include <unistd.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <cstring>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "common/error.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"
#include "server/spectrum_storage.h"

using namespace fwvr;

using fwvr::testing::random_volume;

namespace {

using cdouble = std::complex<double>;


// Direct DFT F[k] = sum_n f[n] w(n) exp(-2 pi i k.n / P), n the centred
// index (i - N/2, ...), w the kernel's spatial weight, in double.
cdouble direct_dft(const Volume& v, const std::array<int, 3>& P, const KernelSpec& kernel, int kx, int ky,
                   int kz) {
  const double two_pi = 2 * std::numbers::pi;
  cdouble sum = 0;
  for (int k = 0; k < v.dims[2]; ++k)
    for (int j = 0; j < v.dims[1]; ++j)
      for (int i = 0; i < v.dims[0]; ++i) {
        const int cx = i - v.dims[0] / 2, cy = j - v.dims[1] / 2, cz = k - v.dims[2] / 2;
        const double w = spatial_weight(kernel, double(cx) / P[0]) * spatial_weight(kernel, double(cy) / P[1]) *
                         spatial_weight(kernel, double(cz) / P[2]);
        const double ph = -two_pi * (double(kx) * cx / P[0] + double(ky) * cy / P[1] + double(kz) * cz / P[2]);
        sum += v.at(i, j, k) * w * cdouble(std::cos(ph), std::sin(ph));
      }
  return sum;
}

SpectrumOptions options_for(const std::string& kernel, double pad = 0.2,
                            SpectrumStorage storage = SpectrumStorage::kFloat32, int threads = 2) {
  SpectrumOptions o;
  o.pad = pad;
  o.kernel = parse_kernel(kernel);
  o.storage = storage;
  o.threads = threads;
  return o;
}

}  // namespace

TEST_CASE("padded sizes follow next_fast_size(ceil((1 + pad) N))", "[spectrum]") {
  const Volume v = random_volume({20, 24, 18}, {1, 1, 1}, 1);
  CHECK(Spectrum::build(v, options_for("cubic", 0.2)).padded_dims() == std::array<int, 3>{24, 30, 24});
  CHECK(Spectrum::build(v, options_for("cubic", 0.0)).padded_dims() == std::array<int, 3>{20, 24, 18});
  CHECK(Spectrum::build(v, options_for("cubic", 1.0)).padded_dims() == std::array<int, 3>{40, 48, 36});
  const Volume odd = random_volume({7, 6, 5}, {1, 1, 1}, 2);
  CHECK(Spectrum::build(odd, options_for("cubic", 0.3)).padded_dims() == std::array<int, 3>{10, 8, 8});
}

TEST_CASE("Spectrum::at equals the direct DFT of the weighted, centred volume", "[spectrum]") {
  // Odd and even sizes, every weight kind (none, B-spline prefilter,
  // premultiplication). Indices far outside [0, P) check periodic wrap and
  // Hermitian symmetry. Tolerance: float FFT rounding, ~1e-6 relative to
  // sum |f w| (a few float ulps times log2(P)); an index or sign mistake is
  // O(1) of that.
  const Volume v = random_volume({7, 6, 5}, {0.5, 1.0, 2.0}, 3);
  for (const char* name : {"cubic", "bspline", "kb6", "es4", "linear+pre", "bspline+pre"}) {
    INFO(name);
    const Spectrum s = Spectrum::build(v, options_for(name, 0.3));
    const auto P = s.padded_dims();
    double scale = 0;
    for (float x : v.data) scale += std::abs(x);
    const KernelSpec kernel = s.options().kernel;  // KB/ES beta tuned to this padding
    scale *= spatial_weight(kernel, 0.5) * 8;       // bound on sum |f w|
    double worst = 0;
    for (int kz = -P[2]; kz < 2 * P[2]; kz += 3)
      for (int ky = -P[1]; ky < 2 * P[1]; ky += 2)
        for (int kx = -P[0] - 1; kx < 2 * P[0]; ++kx) {
          const cdouble exact = direct_dft(v, P, kernel, kx, ky, kz);
          worst = std::max(worst, std::abs(cdouble(s.at(kx, ky, kz)) - exact));
        }
    CHECK(worst < 1e-6 * scale);
  }
}

TEST_CASE("the pruned build equals FFTW's plain 3-D r2c of the whole padded grid", "[spectrum]") {
  // The build transforms along x only the rows that hold voxels and along y
  // only the planes that do (server/spectrum.cpp); the reference pads,
  // centres and weights the volume into the full P_z x P_y x P_x grid and
  // runs one FFTW r2c_3d over all of it. Odd and even N, pad 0 (no zero row;
  // for even N the plane at P/2 holds the voxels at c = -N/2, which builds
  // before this test dropped), 0.2 and 1 (most rows zero), unweighted and
  // weighted kernels, 1 to 3 threads. Tolerance: both are float FFTs of the same values, their sums
  // grouped differently: 1e-6 of sum |f w| (a few ulps times log2 of the
  // size). Skipping one plane of voxels, the smallest mistake a pruning
  // can make, moves the spectrum by that plane's sum, about 1/N of the
  // whole: checked below to exceed the tolerance by far.
  struct Case {
    std::array<int, 3> n;
    double pad;
    const char* kernel;
    int threads;
  };
  for (const Case& c : {Case{{21, 16, 11}, 0.2, "kb6", 3}, Case{{7, 6, 5}, 1.0, "cubic", 1},
                        Case{{12, 10, 8}, 0.0, "bspline", 2}, Case{{12, 10, 8}, 0.0, "cubic", 2},
                        Case{{16, 9, 13}, 0.5, "es4", 3}}) {
    INFO("N " << c.n[0] << " x " << c.n[1] << " x " << c.n[2] << " pad " << c.pad << " " << c.kernel);
    const Volume v = random_volume(c.n, {1, 1, 1}, 11);
    const Spectrum s = Spectrum::build(v, options_for(c.kernel, c.pad, SpectrumStorage::kFloat32, c.threads));
    const auto P = s.padded_dims();
    const KernelSpec kernel = s.options().kernel;
    const int hw = P[0] / 2 + 1;
    auto reference = [&](int skip_k) {
      AlignedVector<float> in(static_cast<size_t>(P[0]) * P[1] * P[2], 0.f);
      for (int k = 0; k < c.n[2]; ++k) {
        if (k == skip_k) continue;
        for (int j = 0; j < c.n[1]; ++j)
          for (int i = 0; i < c.n[0]; ++i) {
            const int cx = i - c.n[0] / 2, cy = j - c.n[1] / 2, cz = k - c.n[2] / 2;
            const double w = spatial_weight(kernel, double(cx) / P[0]) * spatial_weight(kernel, double(cy) / P[1]) *
                             spatial_weight(kernel, double(cz) / P[2]);
            const size_t x = (cx + P[0]) % P[0], y = (cy + P[1]) % P[1], z = (cz + P[2]) % P[2];
            in[(z * P[1] + y) * P[0] + x] = static_cast<float>(v.at(i, j, k) * w);
          }
      }
      AlignedVector<cfloat> out(static_cast<size_t>(P[2]) * P[1] * hw);
      FftPlan::r2c_3d(P[2], P[1], P[0], FftEffort::kEstimate).execute_r2c(in.data(), out.data());
      return out;
    };
    double scale = 0;  // sum |f w|
    for (int k = 0; k < c.n[2]; ++k)
      for (int j = 0; j < c.n[1]; ++j)
        for (int i = 0; i < c.n[0]; ++i)
          scale += std::abs(v.at(i, j, k) * spatial_weight(kernel, double(i - c.n[0] / 2) / P[0]) *
                            spatial_weight(kernel, double(j - c.n[1] / 2) / P[1]) *
                            spatial_weight(kernel, double(k - c.n[2] / 2) / P[2]));
    auto worst_against = [&](const AlignedVector<cfloat>& ref) {
      double worst = 0;
      for (int kz = 0; kz < P[2]; ++kz)
        for (int ky = 0; ky < P[1]; ++ky)
          for (int kx = 0; kx < hw; ++kx)
            worst = std::max(worst, double(std::abs(s.at(kx, ky, kz) - ref[(size_t(kz) * P[1] + ky) * hw + kx])));
      return worst;
    };
    CHECK(worst_against(reference(-1)) < 1e-6 * scale);
    // The check's power: the edge planes of the volume (first and last z),
    // each left out of the reference, are seen.
    CHECK(worst_against(reference(0)) > 1e3 * 1e-6 * scale);
    CHECK(worst_against(reference(c.n[2] - 1)) > 1e3 * 1e-6 * scale);
  }
}

TEST_CASE("ghost columns hold the spectrum at their kx, by Hermitian symmetry and periodicity", "[spectrum]") {
  // P_x = 24: every ghost is a conjugate from the mirrored row (the build's
  // fast path); P_x = 8: ghosts beyond P_x/2 + 4 wrap back into [0, P_x/2]
  // (the general path).
  for (const std::array<int, 3> n : {std::array<int, 3>{20, 9, 7}, std::array<int, 3>{6, 5, 4}}) {
    const Volume v = random_volume(n, {1, 1, 1}, 9);
    for (SpectrumStorage st : {SpectrumStorage::kFloat32, SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
      const Spectrum sp = Spectrum::build(v, options_for("cubic", 0.2, st, 2));
      const StoredSpectrum& s = sp.stored();
      const auto P = sp.padded_dims();
      const int first = -StoredSpectrum::kGhostLeft, last = s.row_len() - StoredSpectrum::kGhostLeft - 1;
      INFO("P_x " << P[0] << " storage " << storage_name(st));
      size_t bad = 0, ghosts = 0;
      for (int kz = 0; kz < P[2]; ++kz)
        for (int ky = 0; ky < P[1]; ++ky)
          for (int kx = first; kx <= last; ++kx) {
            if (kx >= 0 && kx <= P[0] / 2) continue;
            ++ghosts;
            // Spectrum::at reads only columns [0, P_x/2]; the ghost holds
            // the encoding of the value at its kx, at() the conjugate of an
            // encoded one: equal for float and half (sign-symmetric), within
            // one step per component for int16 (an affine map: encode(-x)
            // and -encode(x) may round apart).
            const cfloat d = s.decode(s.element(kx, ky, kz)) - sp.at(kx, ky, kz);
            const float tol = st == SpectrumStorage::kInt16 ? 1.001f * s.scale() : 0.f;
            if (std::abs(d.real()) > tol || std::abs(d.imag()) > tol) ++bad;
          }
      CHECK(ghosts == size_t(s.row_len() - (P[0] / 2 + 1)) * P[1] * P[2]);
      CHECK(bad == 0);
    }
  }
}

TEST_CASE("threads do not change the spectrum", "[spectrum]") {
  const Volume v = random_volume({21, 16, 11}, {1, 1, 1}, 4);
  const Spectrum a = Spectrum::build(v, options_for("kb6", 0.2, SpectrumStorage::kFloat32, 1));
  const Spectrum b = Spectrum::build(v, options_for("kb6", 0.2, SpectrumStorage::kFloat32, 2));
  const auto P = a.padded_dims();
  double worst = 0, ref = std::abs(a.at(0, 0, 0));
  for (int kz = 0; kz < P[2]; ++kz)
    for (int ky = 0; ky < P[1]; ++ky)
      for (int kx = 0; kx <= P[0] / 2; ++kx) worst = std::max(worst, double(std::abs(a.at(kx, ky, kz) - b.at(kx, ky, kz))));
  CHECK(worst <= 1e-6 * ref);  // FFTW may pick other codelets per thread count: rounding only
}

TEST_CASE("the B-spline prefilter is the spatial weight 3 / (2 + cos(2 pi x / P))", "[spectrum]") {
  // Claim: on the periodic DFT grid the cubic B-spline interpolation
  // coefficients c of F (solving sum_n b[n] c[k - n] = F[k] per axis, with
  // b = (1/6, 2/3, 1/6) the sampled B-spline) are the DFT of f(x) times
  // 3 / (2 + cos(2 pi x_i / P_i)) per axis, because the DFT of the circular
  // convolution with b is the multiplication by (2 + cos(2 pi x / P)) / 3.
  // Check: convolve the "bspline" spectrum (built with that weight) with b
  // along all three axes and compare with the unweighted spectrum. Tolerance:
  // float FFT rounding relative to |F(0)|; a wrong weight (e.g. 3 / (2 - cos)
  // or a missing axis) gives O(10%) errors.
  const Volume v = random_volume({12, 10, 9}, {1, 1, 1}, 5);
  const Spectrum c = Spectrum::build(v, options_for("bspline", 0.2));
  const Spectrum f = Spectrum::build(v, options_for("cubic", 0.2));
  REQUIRE(c.padded_dims() == f.padded_dims());
  const auto P = c.padded_dims();
  const double b[3] = {1.0 / 6, 2.0 / 3, 1.0 / 6};
  double worst = 0, worst_unfiltered = 0;
  const double ref = std::abs(f.at(0, 0, 0));
  for (int kz = 0; kz < P[2]; ++kz)
    for (int ky = 0; ky < P[1]; ++ky)
      for (int kx = 0; kx <= P[0] / 2; ++kx) {
        cdouble sum = 0;
        for (int a = -1; a <= 1; ++a)
          for (int bb = -1; bb <= 1; ++bb)
            for (int cc = -1; cc <= 1; ++cc)
              sum += b[a + 1] * b[bb + 1] * b[cc + 1] * cdouble(c.at(kx - a, ky - bb, kz - cc));
        worst = std::max(worst, std::abs(sum - cdouble(f.at(kx, ky, kz))));
        worst_unfiltered = std::max(worst_unfiltered, double(std::abs(c.at(kx, ky, kz) - f.at(kx, ky, kz))));
      }
  CHECK(worst < 2e-6 * ref);
  CHECK(worst_unfiltered > 1e-2 * ref);  // the weight does change the spectrum
}

TEST_CASE("storage float vs int16 vs half: error and bytes", "[spectrum][storage]") {
  // High dynamic range: a dense ball (density 1000) with a fine texture of
  // amplitude 1e-2, i.e. spectrum from |F(0)| ~ 4e6 down to ~1e-1 at high
  // frequencies (over 7 decades).
  Volume v;
  v.dims = {40, 36, 32};
  v.name = "hdr";
  v.data.resize(v.voxel_count());
  std::mt19937 rng(6);
  std::uniform_real_distribution<float> uni(-1.f, 1.f);
  for (int k = 0; k < 32; ++k)
    for (int j = 0; j < 36; ++j)
      for (int i = 0; i < 40; ++i) {
        const double r = std::sqrt(std::pow(i - 20, 2) + std::pow(j - 18, 2) + std::pow(k - 16, 2));
        v.at(i, j, k) = (r < 12 ? 1000.f : 0.f) + 1e-2f * uni(rng);
      }
  const Spectrum sf = Spectrum::build(v, options_for("cubic", 0.2, SpectrumStorage::kFloat32));
  const Spectrum si = Spectrum::build(v, options_for("cubic", 0.2, SpectrumStorage::kInt16));
  const Spectrum sh = Spectrum::build(v, options_for("cubic", 0.2, SpectrumStorage::kHalf));
  const auto P = sf.padded_dims();
  const auto& mi = si.stored();
  const auto& mh = sh.stored();
  double max_abs = 0, sum2 = 0, e2_i = 0, e2_h = 0, worst_i = 0, worst_h_rel = 0, small2 = 0, small_e2_i = 0,
         small_e2_h = 0;
  bool int16_bounded = true, half_bounded = true;
  for (int kz = 0; kz < P[2]; ++kz)
    for (int ky = 0; ky < P[1]; ++ky)
      for (int kx = 0; kx <= P[0] / 2; ++kx) {
        const cfloat x = sf.at(kx, ky, kz), xi = si.at(kx, ky, kz), xh = sh.at(kx, ky, kz);
        max_abs = std::max(max_abs, double(std::abs(x)));
        sum2 += std::norm(x);
        e2_i += std::norm(xi - x);
        e2_h += std::norm(xh - x);
        // int16: per component |error| <= scale / 2 (rounding to the grid),
        // plus float rounding of q scale + offset (offset ~ |F(0)|, 2 ulps).
        const double bi = 0.5 * mi.scale() + 2 * std::abs(mi.offset()) * std::numeric_limits<float>::epsilon();
        int16_bounded &= std::abs(xi.real() - x.real()) <= bi && std::abs(xi.imag() - x.imag()) <= bi;
        worst_i = std::max(worst_i, double(std::abs(xi - x)));
        // half: relative 2^-11 per component (round to nearest, 11 significant
        // bits), absolute 2^-25 scale below half's normal range.
        for (int c = 0; c < 2; ++c) {
          const double a = c ? x.imag() : x.real(), h = c ? xh.imag() : xh.real();
          const double bound = std::ldexp(std::abs(a), -11) * (1 + 1e-6) + std::ldexp(double(mh.scale()), -25) +
                               4 * std::abs(a) * std::numeric_limits<float>::epsilon();
          half_bounded &= std::abs(h - a) <= bound;
          if (std::abs(a) > 1e3 * mh.scale()) worst_h_rel = std::max(worst_h_rel, std::abs(h - a) / std::abs(a));
        }
        if (std::abs(x) < 1e-4 * max_abs && kx + ky + kz > 0) {
          small2 += std::norm(x);
          small_e2_i += std::norm(xi - x);
          small_e2_h += std::norm(xh - x);
        }
      }
  CHECK(int16_bounded);
  CHECK(half_bounded);
  const double nrmse_i = std::sqrt(e2_i / sum2), nrmse_h = std::sqrt(e2_h / sum2);
  const double small_i = std::sqrt(small_e2_i / small2), small_h = std::sqrt(small_e2_h / small2);
  std::printf("storage errors (40x36x32 HDR ball, pad 0.2): int16 NRMSE %.3g, max |err|/max|F| %.3g, "
              "NRMSE over |F| < 1e-4 max %.3g; half NRMSE %.3g, max rel %.3g, NRMSE over small %.3g\n",
              nrmse_i, worst_i / max_abs, small_i, nrmse_h, worst_h_rel, small_h);
  // int16: per component the error is at most scale / 2, so the NRMSE is
  // at most sqrt(2 n) (scale / 2) / sqrt(sum |F|^2) over the n stored values;
  // it would be 1/sqrt(3) of that for errors uniform over the step, but most
  // components here are much smaller than one step and round to the code of
  // 0, which decodes to exactly 0 (the offset is a whole number of steps),
  // so their error is their own value (measured 3.5e-4 = 0.40 of the bound;
  // 6.6e-4 before the offset was snapped, when they all decoded to one
  // nonzero constant). Lower bound 0.2 of the uniform prediction (a quantiser
  // that does nothing fails). On the small coefficients (most of the
  // spectrum's area, which carries the edges) the error is of the order of
  // the values themselves (measured 0.08): the paper's accuracy cost is real
  // for a high-dynamic-range spectrum. half keeps 2^-12 relative on average
  // everywhere (measured 2.3e-4, 2.0e-4): bound 5e-4.
  const double n_values = double(P[0] / 2 + 1) * P[1] * P[2];
  const double bound_i = std::sqrt(2 * n_values) * 0.5 * mi.scale() / std::sqrt(sum2);
  CHECK(nrmse_i > 0.2 * bound_i / std::sqrt(3.0));
  CHECK(nrmse_i <= bound_i);
  CHECK(small_i > 0.03);
  CHECK(nrmse_h < 5e-4);
  CHECK(small_h < 5e-4);
  CHECK(worst_h_rel <= std::ldexp(1.0, -11) * 1.01);

  // Bytes: rows P_y P_z of P_x/2 + 1 + L + G elements rounded up to a
  // multiple of 4, 8 bytes (float) or 4 (two int16, two half), plus the two
  // int wrap tables (P + 2G + 1 entries each).
  const size_t G = StoredSpectrum::kGhost, L = StoredSpectrum::kGhostLeft;
  const size_t elems = (P[0] / 2 + 1 + L + G + 3) / 4 * 4 * size_t(P[1]) * P[2];
  const size_t tables = (P[1] + 2 * G + 1 + P[2] + 2 * G + 1) * sizeof(int);
  CHECK(sf.bytes_held() == elems * 8 + tables);
  CHECK(si.bytes_held() == elems * 4 + tables);
  CHECK(sh.bytes_held() == elems * 4 + tables);
  std::printf("bytes held: float %zu, int16 %zu, half %zu (padded %d x %d x %d)\n", sf.bytes_held(),
              si.bytes_held(), sh.bytes_held(), P[0], P[1], P[2]);
}

TEST_CASE("int16 storage is unbiased: 0 decodes to 0, tiny components carry no common offset", "[spectrum][storage]") {
  // A padded ball: |F(0)| is ~1e3 steps, the far spectrum is far below one
  // step. Were the offset not a whole number of steps, every far component
  // would decode to the same constant b (|b| up to scale / 2) and the image
  // would get a spike M^2 b at its origin. Mean error over the components
  // below a tenth of a step, as a fraction of the step: with the snap it is
  // their own mean value (-x of a symmetric spread), measured ~1e-4.
  Volume v;
  v.dims = {32, 32, 32};
  v.name = "ball";
  v.data.resize(v.voxel_count());
  for (int k = 0; k < 32; ++k)
    for (int j = 0; j < 32; ++j)
      for (int i = 0; i < 32; ++i)
        v.at(i, j, k) = std::hypot(i - 15.5, j - 15.5, k - 15.5) < 10 ? 1.f : 0.f;
  const Spectrum sf = Spectrum::build(v, options_for("cubic", 0.5, SpectrumStorage::kFloat32));
  const Spectrum si = Spectrum::build(v, options_for("cubic", 0.5, SpectrumStorage::kInt16));
  const auto& mi = si.stored();
  // offset / scale is a whole number to float rounding (offset is formed
  // as k scale in float: relative 6e-8 of k ~ 3e4).
  const double k = -static_cast<double>(mi.offset()) / mi.scale();
  CHECK(std::abs(k - std::nearbyint(k)) < 1e-2);
  const int16_t code = static_cast<int16_t>(std::nearbyint(k));
  CHECK(code * mi.scale() + mi.offset() == 0.f);
  const auto P = sf.padded_dims();
  std::complex<double> bias = 0;
  size_t n = 0;
  for (int kz = 0; kz < P[2]; ++kz)
    for (int ky = 0; ky < P[1]; ++ky)
      for (int kx = 0; kx <= P[0] / 2; ++kx) {
        const cfloat x = sf.at(kx, ky, kz);
        if (std::abs(x.real()) < 0.1 * mi.scale() && std::abs(x.imag()) < 0.1 * mi.scale()) {
          bias += std::complex<double>(si.at(kx, ky, kz) - x);
          ++n;
        }
      }
  REQUIRE(n > 1000);
  bias /= static_cast<double>(n);
  std::printf("int16 bias over %zu components below 0.1 step: (%.3g, %.3g) steps\n", n, bias.real() / mi.scale(),
              bias.imag() / mi.scale());
  CHECK(std::abs(bias) < 0.01 * mi.scale());
}

TEST_CASE("encode_row stores the bits encode() stores and returns their squared error", "[spectrum][storage]") {
  // Components over 12 decades and both signs, exact ties of half's
  // rounding (x = 1 + 2^-11: halfway between two halves) and zeros; a row of
  // 37 elements (74 components: on an AVX-512 CPU four steps of the 16-wide
  // loop, one of the 8-wide AVX2 / F16C loop and the scalar tail; else the
  // last two).
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> mant(-1, 1), expo(-12, 0);
  std::vector<cfloat> row(37);
  for (auto& c : row) c = {float(mant(rng) * std::pow(10.0, expo(rng))), float(mant(rng) * std::pow(10.0, expo(rng)))};
  row[3] = {0.f, -0.f};
  row[5] = {1.f + 0x1p-11f, -(1.f + 3 * 0x1p-11f)};
  for (SpectrumStorage st : {SpectrumStorage::kFloat32, SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
    const std::array<int, 3> P{8, 6, 4};
    // Scale chosen so that row[5] / scale lands on the tie (half: scale = 1
    // for max |c| = 2^15, so the map is c / scale = c).
    StoredSpectrum by_element(P, st, -32768.f, 32768.f), by_row(P, st, -32768.f, 32768.f);
    const size_t e0 = by_element.element(0, 1, 2);
    double lost = 0;
    for (size_t i = 0; i < row.size(); ++i) {
      by_element.encode(e0 + i, row[i]);
      lost += std::norm(std::complex<double>(by_element.decode(e0 + i)) - std::complex<double>(row[i]));
    }
    const double lost_row = by_row.encode_row(e0, row.data(), static_cast<int>(row.size()));
    INFO(storage_name(st));
    const size_t bytes = StoredSpectrum::element_bytes(st);
    CHECK(std::memcmp(static_cast<const char*>(by_element.values()) + e0 * bytes,
                      static_cast<const char*>(by_row.values()) + e0 * bytes, row.size() * bytes) == 0);
    // The same terms summed in another order: equal to double rounding.
    CHECK(lost_row == Approx(lost).epsilon(1e-12).margin(0));
    if (st == SpectrumStorage::kFloat32) CHECK(lost_row == 0);
    else CHECK(lost_row > 0);
  }
}

namespace {

// The component range pass B measures for two-byte storage, taken from a
// float build: re, -|im| and |im| over kx in [0, P_x/2] of every row.
std::pair<float, float> component_range(const Spectrum& float_build) {
  const StoredSpectrum& f = float_build.stored();
  const auto P = float_build.padded_dims();
  float lo = std::numeric_limits<float>::max(), hi = -lo;
  for (int kz = 0; kz < P[2]; ++kz)
    for (int ky = 0; ky < P[1]; ++ky)
      for (int kx = 0; kx <= P[0] / 2; ++kx) {
        const cfloat c = f.decode(f.element(kx, ky, kz));
        lo = std::min({lo, c.real(), -std::abs(c.imag())});
        hi = std::max({hi, c.real(), std::abs(c.imag())});
      }
  return {lo, hi};
}

// Every whole row of a float build (ghosts included) encoded by encode_row
// into a separate StoredSpectrum of `storage` for [lo, hi]: what the
// in-place encoding of a build must equal byte for byte.
StoredSpectrum separately_encoded(const Spectrum& float_build, SpectrumStorage storage, float lo, float hi) {
  const StoredSpectrum& f = float_build.stored();
  const auto P = float_build.padded_dims();
  StoredSpectrum ref(P, storage, lo, hi);
  const auto* values = static_cast<const cfloat*>(f.values());
  for (int r = 0; r < P[1] * P[2]; ++r)
    ref.encode_row(static_cast<size_t>(r) * f.row_len(), values + static_cast<size_t>(r) * f.row_len(), f.row_len());
  return ref;
}

}  // namespace

TEST_CASE("two-byte storage holds encode() of the float build's values, bit for bit", "[spectrum][storage]") {
  // Both two-byte storages take the component range pass B measures and
  // encode the finished float array, ghosts included, in place
  // (server/spectrum.cpp, encode_in_place). Reference: the float build of
  // the same volume (same plans and code, so the same values), its range
  // taken as pass B takes it, and every whole row encoded into a separate
  // StoredSpectrum of that range; for half the scale is then max |c| / 2^15
  // of the range, the DC term for this positive volume and weight. 40 x 36
  // x 32 has an fftwf_malloc array, 80^3 (P = 96, 4.5 MiB) a 2 MiB-page
  // mapping (whose upper part the build unmaps). A range missing one row,
  // or an element encoded from a stale, unfinished or overwritten value,
  // differs by more than a bit.
  for (const std::array<int, 3> n : {std::array<int, 3>{40, 36, 32}, std::array<int, 3>{80, 80, 80}}) {
    const Volume v = random_volume(n, {1, 1, 1}, 13);
    const Spectrum sf = Spectrum::build(v, options_for("kb6", 0.2, SpectrumStorage::kFloat32, 2));
    const auto [lo, hi] = component_range(sf);
    for (SpectrumStorage st : {SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
      INFO("N " << n[0] << " storage " << storage_name(st));
      const Spectrum s2 = Spectrum::build(v, options_for("kb6", 0.2, st, 2));
      const StoredSpectrum ref = separately_encoded(sf, st, lo, hi);
      CHECK(s2.stored().scale() == ref.scale());
      CHECK(s2.stored().offset() == ref.offset());
      if (st == SpectrumStorage::kHalf) CHECK(s2.stored().scale() * 32768.f == Approx(std::abs(sf.at(0, 0, 0).real())).epsilon(1e-6));
      REQUIRE(s2.stored().value_bytes() == ref.value_bytes());
      CHECK(std::memcmp(s2.stored().values(), ref.values(), ref.value_bytes()) == 0);
      CHECK(s2.bytes_held() == ref.bytes_held());
    }
  }
}

TEST_CASE("in-place two-byte stores equal a separate encoding, for any P_x and thread count", "[spectrum][storage]") {
  // The in-place encoding writes row r's two-byte values over the floats of
  // row r / 2, by chunks of 32 rows that wait for the rows their output
  // overlaps (server/spectrum.cpp, encode_in_place): with 1, 2, 3 and 7
  // threads the bytes must equal a separate store encoded row by row from
  // the float build of the same thread count (its values; the 1-D plans
  // are the same for every count, so they are expected equal across counts
  // too), and the storage error, summed per chunk in chunk order, must not
  // depend on the count. Sizes: P_x = 30 and 48 (P_x/2 odd and even; a
  // build's P_x is always even, next_fast_size giving even lengths), and
  // P_x = 8, whose ghosts wrap back into [0, P_x/2] (fill_wrapped_ghosts
  // before the encoding); each has over 40 chunks of rows. The error must equal the
  // separate store's sqrt(sum |decode - F|^2 / sum |F|^2), F counted twice
  // for interior kx, to double rounding of the reordered sums (1e-12).
  for (const std::array<int, 3> n : {std::array<int, 3>{25, 30, 40}, std::array<int, 3>{40, 36, 32},
                                     std::array<int, 3>{6, 40, 30}}) {
    const Volume v = random_volume(n, {1, 1, 1}, 21);
    for (SpectrumStorage st : {SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
      std::vector<unsigned char> first_bytes;
      double first_error = -1;
      for (int threads : {1, 2, 3, 7}) {
        const Spectrum sf = Spectrum::build(v, options_for("kb6", 0.2, SpectrumStorage::kFloat32, threads));
        const auto P = sf.padded_dims();
        INFO("P " << P[0] << " x " << P[1] << " x " << P[2] << " storage " << storage_name(st) << " threads "
                  << threads);
        if (n[0] == 25) REQUIRE(P[0] / 2 % 2 == 1);
        if (n[0] == 6) REQUIRE(P[0] <= 16);  // P_x/2 + L >= P_x: wrapping ghosts
        REQUIRE(P[1] * P[2] > 40 * 32);
        const auto [lo, hi] = component_range(sf);
        const Spectrum s2 = Spectrum::build(v, options_for("kb6", 0.2, st, threads));
        const StoredSpectrum ref = separately_encoded(sf, st, lo, hi);
        REQUIRE(s2.stored().value_bytes() == ref.value_bytes());
        CHECK(std::memcmp(s2.stored().values(), ref.values(), ref.value_bytes()) == 0);
        // The error of the separate store, counted as the build counts it.
        double lost = 0, norm2 = 0;
        for (int kz = 0; kz < P[2]; ++kz)
          for (int ky = 0; ky < P[1]; ++ky)
            for (int kx = 0; kx <= P[0] / 2; ++kx) {
              const double twice = kx == 0 || (P[0] % 2 == 0 && kx == P[0] / 2) ? 1 : 2;
              const size_t e = ref.element(kx, ky, kz);
              const std::complex<double> c(sf.stored().decode(e));
              lost += twice * std::norm(std::complex<double>(ref.decode(e)) - c);
              norm2 += twice * std::norm(c);
            }
        CHECK(s2.storage_error() == Approx(std::sqrt(lost / norm2)).epsilon(1e-12).margin(0));
        const auto* bytes = static_cast<const unsigned char*>(s2.stored().values());
        if (first_error < 0) {
          first_bytes.assign(bytes, bytes + s2.stored().value_bytes());
          first_error = s2.storage_error();
        } else {
          CHECK(std::memcmp(first_bytes.data(), bytes, first_bytes.size()) == 0);
          CHECK(s2.storage_error() == first_error);
        }
      }
    }
  }
}

TEST_CASE("a huge array reused as another type keeps its bytes and gives back its tail", "[spectrum][storage]") {
  // 10 MiB of floats (a mapping of five 2 MiB pages) reused as 3 MiB of
  // int16: trim() keeps the two pages that hold them and unmaps the other
  // three (mincore fails with ENOMEM on an unmapped range); the bytes below
  // 3 MiB are unchanged. A small (fftwf_malloc) array is kept whole.
  constexpr size_t kMiB = size_t(1) << 20;
  HugeArray<float> f(10 * kMiB / sizeof(float), HugeFill::kZero);
  for (size_t i = 0; i < f.size(); i += 1000) f[i] = float(i);
  const char* base = reinterpret_cast<const char*>(f.data());
  std::vector<char> head(base, base + 3 * kMiB);
  HugeArray<int16_t> q = std::move(f).reuse_as<int16_t>(3 * kMiB / sizeof(int16_t));
  CHECK(f.size() == 0);
  CHECK(f.data() == nullptr);
  REQUIRE(reinterpret_cast<const char*>(q.data()) == base);
  CHECK(q.size() == 3 * kMiB / sizeof(int16_t));
  const size_t page = static_cast<size_t>(sysconf(_SC_PAGE_SIZE));
  std::vector<unsigned char> residency(2 * kMiB / page);
  auto mapped = [&](size_t offset) {
    return mincore(const_cast<char*>(base) + offset, 2 * kMiB, residency.data()) == 0;
  };
  CHECK(mapped(8 * kMiB));
  q.trim();
  CHECK(std::memcmp(q.data(), head.data(), head.size()) == 0);
  CHECK(mapped(2 * kMiB));
  CHECK_FALSE(mapped(4 * kMiB));
  CHECK_FALSE(mapped(8 * kMiB));
  HugeArray<float> small(1000, HugeFill::kZero);
  small[999] = 1.f;
  HugeArray<uint16_t> h = std::move(small).reuse_as<uint16_t>(10);
  h.trim();
  CHECK(reinterpret_cast<const float*>(h.data())[999] == 1.f);
}

TEST_CASE("storage names", "[spectrum]") {
  for (const auto& n : storage_names()) CHECK(storage_name(parse_storage(n)) == n);
  CHECK(parse_storage("float32") == SpectrumStorage::kFloat32);
  CHECK_THROWS_WITH(parse_storage("int8"), Catch::Contains("int8") && Catch::Contains("half"));
}

TEST_CASE("spectrum rejects bad input", "[spectrum][invalid]") {
  const Volume v = random_volume({8, 8, 8}, {1, 1, 1}, 7);
  SpectrumOptions o = options_for("cubic");
  o.pad = -0.1;
  CHECK_THROWS_WITH(Spectrum::build(v, o), Catch::Contains("pad"));
  o.pad = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(Spectrum::build(v, o), Catch::Contains("pad"));
  o.pad = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(Spectrum::build(v, o), Catch::Contains("pad"));
  o.pad = 1e9;  // P would be 8e9 per axis: rejected before allocating
  CHECK_THROWS_WITH(Spectrum::build(v, o), Catch::Contains("padded length"));
  o.pad = 0.2;
  // Size limits are checked from the dimensions alone, before the data (here
  // one value) is looked at or anything is allocated.
  Volume big;
  big.dims = {4000, 4000, 4000};  // 2406 x 4800 x 4800 stored elements: over 32-bit offsets
  big.data.resize(1);
  CHECK_THROWS_WITH(Spectrum::build(big, o), Catch::Contains("padded size"));
  big.dims = {1000, 1000, 1300};  // ~18 GB at peak for float: over 3/4 of this host's memory?
  o.pad = 1.0;                     // 2000 x 2000 x 2600: 4e10 bytes at peak, over any test host
  CHECK_THROWS_WITH(Spectrum::build(big, o), Catch::Contains("padded size"));
  o.pad = 0.2;
  Volume empty;
  CHECK_THROWS_WITH(Spectrum::build(empty, o), Catch::Contains("empty"));
  Volume wrong = v;
  wrong.data.pop_back();
  CHECK_THROWS_WITH(Spectrum::build(wrong, o), Catch::Contains("values"));
  Volume bad_spacing = v;
  bad_spacing.spacing[1] = 0;
  CHECK_THROWS_WITH(Spectrum::build(bad_spacing, o), Catch::Contains("spacing"));
  o.kernel = KernelSpec{KernelType::kKaiserBessel, 12, true};
  CHECK_THROWS_AS(Spectrum::build(v, o), Error);
}

TEST_CASE("build reports its steps and keeps FFTW wisdom in the named file", "[spectrum]") {
  const Volume v = random_volume({12, 10, 8}, {1, 1, 1}, 41);
  SpectrumOptions o = options_for("kb6", 0.2);
  const std::string path = std::string(FWVR_BINARY_DIR) + "/spectrum_test_wisdom.txt";
  std::remove(path.c_str());
  o.fft_wisdom = path;
  o.effort = FftEffort::kMeasure;
  std::vector<std::string> steps;
  o.progress = [&](const char* step) { steps.push_back(step); };
  const Spectrum a = Spectrum::build(v, o);
  CHECK(steps == std::vector<std::string>{"plan", "pad", "fft", "store"});
  std::FILE* f = std::fopen(path.c_str(), "r");
  REQUIRE(f != nullptr);
  char head[32] = {};
  CHECK(std::fread(head, 1, sizeof head - 1, f) > 0);
  std::fclose(f);
  CHECK(std::string(head).find("fftw") != std::string::npos);  // FFTW's wisdom header
  // Same spectrum without the file and with the plain estimate (planning
  // changes the order of the FFT's sums only: rounding).
  SpectrumOptions plain = options_for("kb6", 0.2);
  const Spectrum b = Spectrum::build(v, plain);
  double worst = 0, peak = 0;
  const auto P = a.padded_dims();
  for (int kz = 0; kz < P[2]; ++kz)
    for (int ky = 0; ky < P[1]; ++ky)
      for (int kx = 0; kx <= P[0] / 2; ++kx) {
        worst = std::max(worst, double(std::abs(a.at(kx, ky, kz) - b.at(kx, ky, kz))));
        peak = std::max(peak, double(std::abs(b.at(kx, ky, kz))));
      }
  CHECK(worst <= 1e-5 * peak);
  std::remove(path.c_str());
}

TEST_CASE("a 512^3 volume in half storage is built and sliced (1024^2 view)", "[spectrum][slow]") {
  // Peak memory: the volume (512 MiB float) and the in-place FFT array of
  // the padded 630^3 (1.0 GB), which the half values (0.5 GB) are encoded
  // into in place: ~1.6 GB.
  // Left out with a notice on machines with less than 6 GB of RAM.
  const double ram_gb = double(sysconf(_SC_PHYS_PAGES)) * double(sysconf(_SC_PAGE_SIZE)) / 1e9;
  if (ram_gb < 6) {
    WARN("skipped: this machine has " << ram_gb << " GB of RAM, the 512^3 build needs ~1.6 GB with room to spare");
    return;
  }
  // Separable volume f(i, j, k) = g(i) g(j) g(k): its DFT is G(kx) G(ky) G(kz)
  // with G the 1-D DFT of g over the centred index, an exact oracle.
  const int n = 512;
  std::vector<double> g(n);
  for (int i = 0; i < n; ++i) g[i] = std::exp(-std::pow((i - n / 2) / 60.0, 2)) + 0.1 * std::cos(0.3 * i);
  Volume v;
  v.dims = {n, n, n};
  v.name = "separable512";
  v.data.resize(v.voxel_count());
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) v.at(i, j, k) = static_cast<float>(g[i] * g[j] * g[k]);
  SpectrumOptions o = options_for("cubic", 0.2, SpectrumStorage::kHalf);
  const Spectrum sp = Spectrum::build(v, o);
  const auto P = sp.padded_dims();
  CHECK(P == std::array<int, 3>{630, 630, 630});
  auto G = [&](int k) {
    cdouble s = 0;
    for (int i = 0; i < n; ++i) s += g[i] * std::polar(1.0, -2 * std::numbers::pi * k * (i - n / 2) / P[0]);
    return s;
  };
  const double peak = std::pow(std::abs(G(0)), 3);
  for (auto [kx, ky, kz] : {std::array<int, 3>{0, 0, 0}, {3, 1, 2}, {40, 0, 7}, {19, 601, 33}}) {
    const cdouble want = G(kx) * G(ky) * G(kz);
    const cdouble got(sp.at(kx, ky, kz));
    // half: 2^-11 relative per component, plus the 2^-25 scale floor and the
    // float FFT's rounding (1e-6 of the peak over log2(630^3) stages).
    CHECK(std::abs(got - want) <= std::ldexp(std::abs(want), -10) + 1e-6 * peak);
  }
  // A 1024^2 view, pixel 1/2: the centre sample is F(0) times the scale.
  SliceRequest rq;
  rq.basis = make_view_basis({1, 0.7, 0.4});
  rq.size = 1024;
  rq.pixel = 0.5;
  rq.kernel = parse_kernel("cubic");
  const HalfSpectrum a0 = extract_slice(sp, rq);
  const double scale = sp.voxel_volume() / (rq.pixel * rq.pixel);
  CHECK(std::abs(cdouble(a0(0, 0)) - scale * cdouble(sp.at(0, 0, 0))) <= 1e-6 * scale * peak);
  std::printf("512^3 half: bytes held %zu (%.0f MiB)\n", sp.bytes_held(), sp.bytes_held() / 1048576.0);
}
