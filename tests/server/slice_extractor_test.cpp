#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdio>
#include <limits>
#include <numbers>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "common/error.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "common/image_synthesis.h"
#include "server/volume_io.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

using namespace fwvr;
using fwvr::testing::build_spectrum;

using fwvr::testing::random_volume;

namespace {

using cdouble = std::complex<double>;
constexpr double kTwoPi = 2 * std::numbers::pi;


SliceRequest request(Vec3 d, int M, double s, const std::string& kernel) {
  SliceRequest r;
  r.basis = make_view_basis(d);
  r.size = M;
  r.pixel = s;
  r.kernel = parse_kernel(kernel);
  r.band_limit = false;  // the periodic DFT, as the oracles compute it; see "band limit"
  return r;
}

Image render(const Spectrum& sp, const SliceRequest& r, int threads = 2) {
  ImageSynthesiser synth(r.size);
  return synth.synthesise(extract_slice(sp, r, threads));
}

double max_abs(const std::vector<float>& x) {
  double m = 0;
  for (float v : x) m = std::max(m, double(std::abs(v)));
  return m;
}

// On-grid response of a kernel per axis, D(t) = sum_n k(n) cos(2 pi n t),
// times the spatial weight: what interpolation at integer indices multiplies
// the volume by (1 for the interpolating kernels).
double grid_response(const KernelSpec& k, double t) {
  double d = 0;
  for (int n = -k.width; n <= k.width; ++n) d += kernel_value(k, n) * std::cos(kTwoPi * n * t);
  return d * spatial_weight(k, t);
}

// Expected image of an axis-aligned view whose slice grid lies on the
// spectrum grid: M s = P_b s_b = P_c s_c for the image axes b, c, M a
// multiple k_b P_b of each. Pixel (c, r) on the axis offsets
// n_b = sigma_u (c - M/2) / k_b, n_c = sigma_v (r - M/2) / k_c (zero where
// they are not integers), value k_b k_c s_a sum_{n_a} f(n) g(n), with
// g = prod_i grid_response(x_i / P_i), over the periodically replicated
// padded volume (here it fits: N < P).
Image axis_oracle(const Volume& vol, const std::array<int, 3>& P, const ViewBasis& b, int M,
                  const KernelSpec& kernel, bool plain) {
  int axis_u = 0, axis_v = 0, axis_d = 0;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(b.u[i]) > 0.5) axis_u = i;
    if (std::abs(b.v[i]) > 0.5) axis_v = i;
    if (std::abs(b.d[i]) > 0.5) axis_d = i;
  }
  const int su = b.u[axis_u] > 0 ? 1 : -1, sv = b.v[axis_v] > 0 ? 1 : -1;
  const int ku = M / P[axis_u], kv = M / P[axis_v];
  std::array<std::vector<double>, 3> g;  // g[i][n + N_i/2] = grid_response(n / P_i)
  for (int i = 0; i < 3; ++i)
    for (int n = -vol.dims[i] / 2; n < vol.dims[i] - vol.dims[i] / 2; ++n)
      g[i].push_back(plain ? 1.0 : grid_response(kernel, double(n) / P[i]));
  Image img(M, M);
  for (int r = 0; r < M; ++r)
    for (int c = 0; c < M; ++c) {
      if ((c - M / 2) % ku != 0 || (r - M / 2) % kv != 0) continue;
      std::array<int, 3> n{};
      n[axis_u] = su * (c - M / 2) / ku;
      n[axis_v] = sv * (r - M / 2) / kv;
      double sum = 0;
      for (int na = -vol.dims[axis_d] / 2; na < vol.dims[axis_d] - vol.dims[axis_d] / 2; ++na) {
        n[axis_d] = na;
        std::array<int, 3> idx{};
        bool inside = true;
        for (int i = 0; i < 3; ++i) {
          idx[i] = n[i] + vol.dims[i] / 2;
          inside &= idx[i] >= 0 && idx[i] < vol.dims[i];
        }
        if (inside) sum += vol.at(idx[0], idx[1], idx[2]) * g[0][idx[0]] * g[1][idx[1]] * g[2][idx[2]];
      }
      img.at(c, r) = static_cast<float>(ku * kv * vol.spacing[axis_d] * sum);
    }
  return img;
}

const std::vector<std::string> kAllKernels = {"nearest", "linear", "cubic", "bspline", "linear+pre",
                                              "cubic+pre", "bspline+pre", "kb4", "kb6", "kb8",
                                              "es4", "es6", "es8", "kb6-pre"};

bool interpolating(const std::string& k) {
  return k == "nearest" || k == "linear" || k == "cubic" || k == "bspline";
}

}  // namespace

TEST_CASE("axis-aligned views on the spectrum grid are exact", "[slice]") {
  // 20 x 24 x 18 random volume, pad 0.2: P = (24, 30, 24); spacing chosen so
  // P_i s_i = 30 on every axis (anisotropic: 1.25, 1, 1.25). Views along +-y
  // use M = P = 24, s = 1.25 (the plain case); views along +-x and +-z need
  // M = lcm(24, 30) = 120, s = 0.25, so every image axis steps through whole
  // periods of the spectrum grid. The interpolating kernels must give the
  // plain voxel sum x spacing; every kernel must give the sum weighted by its
  // on-grid response (KB/ES and +pre are not interpolating: that weighted
  // sum is their exact on-grid result). Tolerance: float rounding of the
  // 3-D and 2-D FFTs, 2e-5 of the largest pixel (measured <= 3e-6), times the
  // largest spatial weight over the volume: the FFT rounds f w, and for
  // premultiplied kernels w = 1 / khat grows towards the volume's edge (kb8
  // with beta tuned to 20 % padding: measured 3.4e-5 of the largest pixel).
  const Volume vol = random_volume({20, 24, 18}, {1.25, 1.0, 1.25}, 11);
  for (const auto& name : kAllKernels) {
    const Spectrum sp = build_spectrum(vol, name, 0.2);
    REQUIRE(sp.padded_dims() == std::array<int, 3>{24, 30, 24});
    for (Vec3 d : {Vec3{1, 0, 0}, Vec3{-1, 0, 0}, Vec3{0, 1, 0}, Vec3{0, -1, 0}, Vec3{0, 0, 1}, Vec3{0, 0, -1}}) {
      const bool along_y = d.y != 0;
      const int M = along_y ? 24 : 120;
      const SliceRequest rq = request(d, M, along_y ? 1.25 : 0.25, name);
      const Image img = render(sp, rq);
      const Image weighted = axis_oracle(vol, sp.padded_dims(), rq.basis, M, sp.resolve(rq.kernel), false);
      double worst = 0;
      for (size_t i = 0; i < img.pixels.size(); ++i)
        worst = std::max(worst, double(std::abs(img.pixels[i] - weighted.pixels[i])));
      double wmax = 1;
      for (int a = 0; a < 3; ++a) {
        double m = 0;
        for (int n = -vol.dims[a] / 2; n < vol.dims[a] - vol.dims[a] / 2; ++n)
          m = std::max(m, spatial_weight(sp.options().kernel, double(n) / sp.padded_dims()[a]));
        wmax *= m;
      }
      INFO(name << " d = " << d.x << "," << d.y << "," << d.z << " max weight " << wmax);
      CHECK(worst <= 2e-5 * std::max(1.0, wmax) * max_abs(weighted.pixels));
      if (interpolating(name)) {
        const Image plain = axis_oracle(vol, sp.padded_dims(), rq.basis, M, sp.resolve(rq.kernel), true);
        double worst_plain = 0;
        for (size_t i = 0; i < img.pixels.size(); ++i)
          worst_plain = std::max(worst_plain, double(std::abs(img.pixels[i] - plain.pixels[i])));
        CHECK(worst_plain <= 2e-5 * max_abs(plain.pixels));
      }
    }
  }
}

#if FWVR_HAVE_DATA
TEST_CASE("axis-aligned views of the CT head are exact", "[slice][data]") {
  // Stanford CThead, 256 x 256 x 113, spacing (1, 1, 2), pad 0.2: P = (320,
  // 320, 140). Only +-z qualify for the grid oracle (its image axes have
  // P_x s_x = P_y s_y = 320; along x or y the image axes would need
  // P_z s_z = 280 = 320). M = 320, s = 1. Interpolating kernels: the plain
  // voxel sum x 2 mm; KB: its on-grid weighted sum. Tolerance as for the
  // random volumes, 2e-5 of the largest pixel (float FFT rounding).
  const Volume vol = read_volume(FWVR_DATA_DIR "/cthead_stanford/CThead.nhdr");
  REQUIRE(vol.dims == std::array<int, 3>{256, 256, 113});
  for (const char* name : {"cubic", "bspline", "kb6"}) {
    const Spectrum sp = build_spectrum(vol, name, 0.2);
    REQUIRE(sp.padded_dims() == std::array<int, 3>{320, 320, 140});
    for (Vec3 d : {Vec3{0, 0, 1}, Vec3{0, 0, -1}}) {
      const SliceRequest rq = request(d, 320, 1.0, name);
      const Image img = render(sp, rq);
      const Image want = axis_oracle(vol, sp.padded_dims(), rq.basis, 320, sp.resolve(rq.kernel), interpolating(name));
      double worst = 0;
      for (size_t i = 0; i < img.pixels.size(); ++i)
        worst = std::max(worst, double(std::abs(img.pixels[i] - want.pixels[i])));
      INFO(name << " d.z = " << d.z << " worst " << worst << " of " << max_abs(want.pixels));
      CHECK(worst <= 2e-5 * max_abs(want.pixels));
    }
  }
}
#endif

TEST_CASE("slice samples against the direct DFT of the padded volume", "[slice][oracle]") {
  // 24^3 random volume (fills its box: the hardest case for dishing and
  // aliasing), unit spacing, M = 24, s = 1, three oblique views (kappa
  // reaches beyond P/2 and wraps); every sample
  // A_0[m] (Nyquist row and column excluded) against
  // (1 / s^2) (-1)^(m1+m2) F(kappa), F(kappa) = sum_n f[n] exp(-2 pi i kappa.n / P)
  // summed directly in double. Error measures: NRMSE over the slice and the
  // largest error relative to |F(0)|. Bounds: measured values (printed)
  // times ~1.5, rounded up; they follow the reasoning of docs/method.md: the
  // error is the dishing 1 - khat(t) at the object's edge t = N / 2P (pad 0.2:
  // t = 0.4, pad 1: t = 0.25) plus aliasing khat(1 - t) / khat(t); KB/ES
  // have beta tuned to the padding (interpolation_kernel.h), so their main
  // lobe ends before the first replica at either padding.
  struct Bound {
    const char* kernel;
    double nrmse_02, nrmse_10;  // pad 0.2, pad 1.0
  };
  // Measured NRMSE (pad 0.2 / pad 1.0): nearest 0.29 / 0.14, linear 0.13 /
  // 0.037, cubic 0.11 / 0.014, bspline 0.046 / 2.2e-3, linear+pre 0.80 / 0.24,
  // cubic+pre 0.28 / 0.046, kb4 4.0e-3 / 2.5e-4, kb6 3.5e-4 / 3.9e-6, kb8
  // 2.0e-5 / 1.7e-7, es4 1.0e-2 / 4.5e-4, es6 2.7e-4 / 4.3e-6, es8 6.5e-6 /
  // 1.7e-7 (with beta fixed for oversampling 2 instead, kb6 at pad 0.2 was
  // 1.1e-2 and kb8 2.7e-3). The NRMSE of this non-negative volume is dominated by the
  // low frequencies (|F(0)| = N^3 / 2 against ~sqrt(N^3 / 12) elsewhere), so
  // it mostly measures how well the kernel keeps the object's mean: +pre on
  // the short interpolating kernels is *worse* than none, because at the
  // grid points (DC included) interpolation is exact and the weight 1 / khat
  // then scales the object up (mean of 1 / sinc^2 over |t| < 0.4 is ~1.24
  // per axis for linear). kb8 / es8 at pad 1 reach float rounding (~1e-7).
  // Bounds: 1.5 x measured, rounded up, with 5e-7 as the float floor.
  const Bound bounds[] = {
      {"nearest", 0.45, 0.21},   {"linear", 0.2, 0.055},    {"cubic", 0.16, 0.021},
      {"bspline", 0.07, 3.3e-3}, {"linear+pre", 1.2, 0.36}, {"cubic+pre", 0.42, 0.07},
      {"kb4", 6e-3, 3.9e-4},     {"kb6", 5.3e-4, 5.8e-6},   {"kb8", 3e-5, 5e-7},
      {"es4", 1.6e-2, 6.9e-4},   {"es6", 4e-4, 6.5e-6},     {"es8", 1e-5, 5e-7},
  };
  const Volume vol = random_volume({24, 24, 24}, {1, 1, 1}, 12);
  const int M = 24;
  const std::vector<Vec3> dirs = {{1, 2, 3}, {-0.3, 0.7, 0.2}, {0.9, -0.1, 0.4}};
  for (double pad : {0.2, 1.0}) {
    std::vector<std::vector<cdouble>> exact;  // per direction, per sample (m2 + M/2) * (M/2) + m1
    const Spectrum probe = build_spectrum(vol, "cubic", pad);
    const auto P = probe.padded_dims();
    for (const Vec3& d : dirs) {
      const ViewBasis b = make_view_basis(d);
      std::vector<cdouble> e;
      for (int m2 = -M / 2 + 1; m2 < M / 2; ++m2)
        for (int m1 = 0; m1 < M / 2; ++m1) {
          double kap[3];
          for (int i = 0; i < 3; ++i) kap[i] = P[i] * (m1 * b.u[i] + m2 * b.v[i]) / M;
          std::vector<cdouble> ex(24), ey(24), ez(24);
          for (int n = 0; n < 24; ++n) {
            ex[n] = std::polar(1.0, -kTwoPi * kap[0] * (n - 12) / P[0]);
            ey[n] = std::polar(1.0, -kTwoPi * kap[1] * (n - 12) / P[1]);
            ez[n] = std::polar(1.0, -kTwoPi * kap[2] * (n - 12) / P[2]);
          }
          cdouble sum = 0;
          for (int k = 0; k < 24; ++k) {
            cdouble sy = 0;
            for (int j = 0; j < 24; ++j) {
              cdouble sx = 0;
              for (int i = 0; i < 24; ++i) sx += double(vol.at(i, j, k)) * ex[i];
              sy += sx * ey[j];
            }
            sum += sy * ez[k];
          }
          e.push_back(sum);
        }
      exact.push_back(std::move(e));
    }
    for (const Bound& bd : bounds) {
      const Spectrum sp = build_spectrum(vol, bd.kernel, pad);
      double e2 = 0, f2 = 0, worst = 0, dc = 0;
      for (size_t di = 0; di < dirs.size(); ++di) {
        const HalfSpectrum a = extract_slice(sp, request(dirs[di], M, 1.0, bd.kernel));
        size_t idx = 0;
        for (int m2 = -M / 2 + 1; m2 < M / 2; ++m2)
          for (int m1 = 0; m1 < M / 2; ++m1, ++idx) {
            const cdouble want = ((m1 + m2) % 2 ? -1.0 : 1.0) * exact[di][idx];
            const cdouble got = a(m1, (m2 + M) % M);
            e2 += std::norm(got - want);
            f2 += std::norm(want);
            worst = std::max(worst, std::abs(got - want));
            dc = std::max(dc, std::abs(want));
          }
      }
      const double nrmse = std::sqrt(e2 / f2), bound = pad < 0.5 ? bd.nrmse_02 : bd.nrmse_10;
      std::printf("oracle pad %.1f %-12s NRMSE %.3e  max err / |F(0)| %.3e  (bound %.0e)\n", pad, bd.kernel,
                  nrmse, worst / dc, bound);
      INFO(bd.kernel << " pad " << pad);
      CHECK(nrmse < bound);
    }
  }
}

TEST_CASE("sum rule: pixel sum x s^2 = voxel sum x voxel volume", "[slice]") {
  // The pixel sum is A_0[0, 0] = (voxel volume / s^2) x interpolated F(0).
  // kappa = 0 is a grid point, so the interpolating kernels give F(0) exactly
  // and the rule holds to float rounding; KB/ES give their on-grid response
  // sum_n f(n) prod_i w D(n_i / P_i) (exactly, which is checked too), off the
  // plain rule by their aliased tails at DC (measured: kb4 4.3%, es6 0.9%, kb8 0.2%,
  // printed). Tolerance: 1e-5 relative (c2r of M^2 values and the float sum
  // of M^2 pixels).
  const Volume vol = random_volume({18, 22, 15}, {0.7, 1.1, 1.6}, 13);
  double voxel_sum = 0;
  for (float x : vol.data) voxel_sum += x;
  const double plain = voxel_sum * vol.voxel_volume();
  for (const char* name : {"nearest", "linear", "cubic", "bspline", "kb4", "kb8", "es6"}) {
    const Spectrum sp = build_spectrum(vol, name, 0.2);
    const auto& P = sp.padded_dims();
    const KernelSpec k = sp.resolve(parse_kernel(name));  // beta tuned to the padding
    std::array<std::vector<double>, 3> g;
    for (int a = 0; a < 3; ++a)
      for (int n = 0; n < vol.dims[a]; ++n) g[a].push_back(grid_response(k, double(n - vol.dims[a] / 2) / P[a]));
    double weighted = 0;
    for (int kk = 0; kk < vol.dims[2]; ++kk)
      for (int j = 0; j < vol.dims[1]; ++j)
        for (int i = 0; i < vol.dims[0]; ++i) weighted += vol.at(i, j, kk) * g[0][i] * g[1][j] * g[2][kk];
    weighted *= vol.voxel_volume();
    for (Vec3 d : {Vec3{1, 2, 3}, Vec3{-0.5, 0.2, 0.1}, Vec3{0, 0, 1}}) {
      const SliceRequest rq = request(d, 40, 0.9, name);
      const Image img = render(sp, rq);
      double pixel_sum = 0;
      for (float x : img.pixels) pixel_sum += x;
      const double got = pixel_sum * rq.pixel * rq.pixel;
      INFO(name << " d = " << d.x << "," << d.y << "," << d.z);
      CHECK(std::abs(got - weighted) < 1e-5 * plain);
      if (interpolating(name)) CHECK(std::abs(got - plain) < 1e-5 * plain);
      if (d.z == 1) std::printf("sum rule: %-8s pixel sum x s^2 / (voxel sum x voxel volume) - 1 = %.3e\n", name, got / plain - 1);
    }
  }
}

TEST_CASE("the Hermitian half equals the full complex computation", "[slice]") {
  // Full M x M slice X[k1, k2] = (vv / s^2) (-1)^(m1+m2) S(m) from
  // sample_spectrum at every m in [-M/2, M/2)^2 (no averaging), complex
  // inverse DFT (c2c, sign +1) / M^2: its real part must equal the c2r image
  // of extract_slice's half (whose Nyquist averages are exactly the
  // Hermitian part of the full array). The sampler is Hermitian (it mirrors
  // kappa_x < 0), so the full array's anti-Hermitian part lives only on its
  // Nyquist row and column, (S(-M/2, m2) - S(M/2, m2)) / 2: the imaginary part
  // is bounded by the sum of those / M^2 (0 for a band-limited object; here,
  // a white random volume, a few % of the peak) plus rounding. Tolerance:
  // float rounding of two different FFTs and of the samples, 1e-5 of the
  // largest pixel.
  const Volume vol = random_volume({17, 20, 14}, {1.0, 0.8, 1.3}, 14);
  const int M = 32;
  for (const char* name : {"cubic", "kb6", "linear"}) {
    const Spectrum sp = build_spectrum(vol, name, 0.2);
    for (Vec3 d : {Vec3{1, 2, 3}, Vec3{0.2, -1, 0.3}}) {
      const SliceRequest rq = request(d, M, 0.85, name);
      const Image img = render(sp, rq);
      const auto& P = sp.padded_dims();
      const auto& sps = sp.spacing();
      AlignedVector<cfloat> full(size_t(M) * M), out(full.size());
      const double scale = sp.voxel_volume() / (rq.pixel * rq.pixel);
      for (int m2 = -M / 2; m2 < M / 2; ++m2)
        for (int m1 = -M / 2; m1 < M / 2; ++m1) {
          double kap[3];
          for (int i = 0; i < 3; ++i) kap[i] = P[i] * sps[i] * (m1 * rq.basis.u[i] + m2 * rq.basis.v[i]) / (M * rq.pixel);
          const cfloat v = sample_spectrum(sp, rq.kernel, kap[0], kap[1], kap[2]);
          full[size_t((m2 + M) % M) * M + (m1 + M) % M] = float(((m1 + m2) & 1 ? -1 : 1) * scale) * v;
        }
      double anti = 0;  // sum over the Nyquist row and column of |X - conj(X partner)| / 2
      for (int k = 0; k < M; ++k)
        for (auto [k1, k2] : {std::pair{M / 2, k}, std::pair{k, M / 2}}) {
          const cfloat x = full[size_t(k2) * M + k1], y = full[size_t((M - k2) % M) * M + (M - k1) % M];
          anti += 0.5 * std::abs(x - std::conj(y));
        }
      const FftPlan plan = FftPlan::c2c_2d(M, M, +1, FftEffort::kEstimate);
      plan.execute_c2c(full.data(), out.data());
      double worst_re = 0, worst_im = 0;
      const double peak = max_abs(img.pixels);
      for (int r = 0; r < M; ++r)
        for (int c = 0; c < M; ++c) {
          const cfloat z = out[size_t(r) * M + c] / float(M * M);
          worst_re = std::max(worst_re, double(std::abs(z.real() - img.at(c, r))));
          worst_im = std::max(worst_im, double(std::abs(z.imag())));
        }
      INFO(name);
      CHECK(worst_re < 1e-5 * peak);
      CHECK(worst_im < anti / (M * M) + 1e-5 * peak);
      CHECK(worst_im > 0.1 * anti / (M * M));  // the bound is not vacuous: the Nyquist asymmetry shows
    }
  }
}

TEST_CASE("a centred blob projects to the centre pixel", "[slice]") {
  // Gaussian blob centred on voxel N/2 (the world origin) in even and odd
  // volumes: every view's maximum is pixel (M/2, M/2), and the image is
  // point-symmetric about it (the projection of a symmetric blob), to 1e-3
  // of the peak (the voxelised blob is symmetric only about voxel N/2 on
  // even axes up to the one-voxel-longer negative side, which is ~0 here).
  for (std::array<int, 3> dims : {std::array<int, 3>{32, 32, 32}, std::array<int, 3>{31, 33, 29}}) {
    Volume vol;
    vol.dims = dims;
    vol.spacing = {1, 1, 1};
    vol.data.resize(vol.voxel_count());
    for (int k = 0; k < dims[2]; ++k)
      for (int j = 0; j < dims[1]; ++j)
        for (int i = 0; i < dims[0]; ++i) {
          const double r2 = std::pow(i - dims[0] / 2, 2) + std::pow(j - dims[1] / 2, 2) + std::pow(k - dims[2] / 2, 2);
          vol.at(i, j, k) = static_cast<float>(std::exp(-r2 / (2 * 2.5 * 2.5)));
        }
    for (const char* name : {"cubic", "kb6", "nearest"}) {
      const Spectrum sp = build_spectrum(vol, name, 0.2);
      for (Vec3 d : {Vec3{1, 0, 0}, Vec3{1, 2, 3}, Vec3{-0.4, 0.3, -1}}) {
        const int M = 40;
        const Image img = render(sp, request(d, M, 1.0, name));
        const auto it = std::max_element(img.pixels.begin(), img.pixels.end());
        const int at = static_cast<int>(it - img.pixels.begin());
        INFO(name << " dims " << dims[0] << " d = " << d.x << "," << d.y << "," << d.z);
        CHECK(at % M == M / 2);
        CHECK(at / M == M / 2);
        double asym = 0;
        for (int r = 1; r < M; ++r)
          for (int c = 1; c < M; ++c) asym = std::max(asym, double(std::abs(img.at(c, r) - img.at(M - c, M - r))));
        CHECK(asym < 1e-3 * *it);
      }
    }
  }
}

TEST_CASE("premultiplication flattens dishing", "[slice]") {
  // A uniform cube 32^3 of density 1 (its whole box), pad 0.2 (P = 40), view
  // along z with s = 0.75, M = 64: kappa_x = 40 m / 48 is off the grid, so
  // dishing shows along the image axes. Reference: the same slice from the
  // exact DFT of the cube (a product of three Dirichlet sums, in double).
  // Profile: the centre row within 10 world units of the axis; flatness =
  // (max - min) / mean of the profile (a shape measure: a global factor
  // cancels). Measured: ideal 0.054 (ringing of the band-limited cube edge),
  // linear 0.24, linear+pre 0.096, cubic 0.067, cubic+pre 0.048, kb6 0.048.
  // Bounds: linear+pre < 0.6 x linear, cubic+pre < 0.9 x cubic (cubic dishes
  // little: at 10 / 40 its khat is 0.95), kb6 within 0.02 of the ideal.
  // Premultiplication does not make the short kernels accurate, though: at
  // the grid points (here the whole viewing axis, kappa_z = 0, and DC)
  // interpolation is exact, so the weight 1 / khat is never undone there and
  // scales the image up: linear+pre reads ~1.5x the thickness at the centre
  // (measured 48.0 against 31.8). Checked below as > 1.2x, so a change in
  // that behaviour shows.
  Volume vol;
  vol.dims = {32, 32, 32};
  vol.data.assign(vol.voxel_count(), 1.f);
  const int M = 64;
  const double s = 0.75;
  const Vec3 d{0, 0, 1};
  auto profile_flatness = [&](const Image& img) {
    double lo = 1e300, hi = -1e300, sum = 0;
    int n = 0;
    for (int c = 0; c < M; ++c)
      if (std::abs((c - M / 2) * s) <= 10) {
        const double p = img.at(c, M / 2);
        lo = std::min(lo, p);
        hi = std::max(hi, p);
        sum += p;
        ++n;
      }
    return (hi - lo) / (sum / n);
  };
  // Exact slice: F(kappa) = prod_i sum_{n=-16}^{15} exp(-2 pi i kappa_i n / 40).
  const ViewBasis b = make_view_basis(d);
  HalfSpectrum exact(M);
  for (int k2 = 0; k2 < M; ++k2)
    for (int k1 = 0; k1 <= M / 2; ++k1) {
      const int m1 = k1 == M / 2 ? -M / 2 : k1, m2 = k2 < M / 2 ? k2 : k2 - M;
      cdouble f = 1;
      for (int i = 0; i < 3; ++i) {
        const double kap = 40 * (m1 * b.u[i] + m2 * b.v[i]) / (M * s);
        cdouble t = 0;
        for (int n = -16; n < 16; ++n) t += std::polar(1.0, -kTwoPi * kap * n / 40);
        f *= t;
      }
      exact(k1, k2) = cfloat(((m1 + m2) & 1 ? -1.0 : 1.0) / (s * s) * f);
    }
  for (int k1 : {0, M / 2})  // Hermitian self-conjugate columns, as extract_slice makes them
    for (int k2 = 0; k2 <= M / 2; ++k2) {
      const int p = (M - k2) % M;
      const cfloat x = 0.5f * (exact(k1, k2) + std::conj(exact(k1, p)));
      exact(k1, k2) = x;
      exact(k1, p) = std::conj(x);
    }
  ImageSynthesiser synth(M);
  const double ideal = profile_flatness(synth.synthesise(exact));
  auto flatness = [&](const char* name, double* centre = nullptr) {
    const Spectrum sp = build_spectrum(vol, name, 0.2);
    REQUIRE(sp.padded_dims()[0] == 40);
    const Image img = render(sp, request(d, M, s, name));
    if (centre) *centre = img.at(M / 2, M / 2);
    const double f = profile_flatness(img);
    std::printf("dishing: %-10s profile (max - min) / mean = %.4f (ideal %.4f)\n", name, f, ideal);
    return f;
  };
  double centre_lin_pre = 0;
  const double lin = flatness("linear"), lin_pre = flatness("linear+pre", &centre_lin_pre);
  const double cub = flatness("cubic"), cub_pre = flatness("cubic+pre");
  CHECK(ideal < 0.08);
  CHECK(lin > 0.15);  // dishing is there to be removed
  CHECK(lin_pre < 0.6 * lin);
  CHECK(cub_pre < 0.9 * cub);
  CHECK(std::abs(flatness("kb6") - ideal) < 0.02);
  CHECK(centre_lin_pre > 1.2 * 32);
}

TEST_CASE("storage precision seen in the image", "[slice][storage]") {
  // CT-like high dynamic range: a ball of density 1000 with texture of 1 and
  // a small bright insert. Image NRMSE against the float-storage image:
  // measured int16 1.4e-4, half 1.5e-4 (the image is dominated by the low
  // frequencies, which both keep well; see the spectrum test for the small
  // coefficients int16 loses). Bounds: 4x measured.
  Volume vol;
  vol.dims = {48, 48, 40};
  vol.data.resize(vol.voxel_count());
  std::mt19937 rng(15);
  std::uniform_real_distribution<float> uni(-1.f, 1.f);
  for (int k = 0; k < 40; ++k)
    for (int j = 0; j < 48; ++j)
      for (int i = 0; i < 48; ++i) {
        const double r = std::sqrt(std::pow(i - 24, 2) + std::pow(j - 24, 2) + std::pow(k - 20, 2));
        const double ri = std::sqrt(std::pow(i - 30, 2) + std::pow(j - 20, 2) + std::pow(k - 22, 2));
        vol.at(i, j, k) = (r < 16 ? 1000.f : 0.f) + (ri < 3 ? 2000.f : 0.f) + uni(rng);
      }
  const SliceRequest rq = request({1, 2, 3}, 64, 1.0, "cubic");
  const Image ref = render(build_spectrum(vol, "cubic", 0.2), rq);
  double ref2 = 0;
  for (float x : ref.pixels) ref2 += double(x) * x;
  for (SpectrumStorage st : {SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
    const Spectrum sp = build_spectrum(vol, "cubic", 0.2, st);
    const Image img = render(sp, rq);
    double e2 = 0, worst = 0;
    for (size_t i = 0; i < img.pixels.size(); ++i) {
      e2 += std::pow(double(img.pixels[i]) - ref.pixels[i], 2);
      worst = std::max(worst, double(std::abs(img.pixels[i] - ref.pixels[i])));
    }
    const double nrmse = std::sqrt(e2 / ref2);
    std::printf("image error vs float storage: %-5s NRMSE %.3e, max %.3e of peak %.3e; bytes %zu\n",
                storage_name(st).c_str(), nrmse, worst, max_abs(ref.pixels), sp.bytes_held());
    CHECK(nrmse < 6e-4);
    CHECK(nrmse > 1e-6);  // the storage is really reduced
  }
}

TEST_CASE("threads do not change the slice", "[slice]") {
  // Each sample is computed by the same code whatever thread takes its unit
  // (a span of column tiles of one tile row, from the queue of the rows
  // above or below the centre: TileQueue in server/slice_extractor.cpp), so
  // every thread count gives the same bits, on both gathers. M = 50: 4 tile
  // rows (3 above the centre, 1 below), one span each, fewer units than 7
  // threads; M = 200: 13 tile rows (7 and 6), 2 spans each, walked in a
  // serpentine; with and without the band limit (zero units beyond it).
  // The profile shows that a second thread took units at least once,
  // without which the comparison would say nothing. Every storage: int16
  // has its own AVX2 gather for W 5..6 (the rows' tails packed in pairs).
  const Volume vol = random_volume({30, 26, 20}, {1, 1, 1}, 16);
  bool shared = false;
  for (SpectrumStorage st : {SpectrumStorage::kFloat32, SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
    const Spectrum sp = build_spectrum(vol, "kb6", 0.2, st);
    for (GatherPath path : {GatherPath::kPortable, GatherPath::kAvx2}) {
      if (!gather_available(path)) continue;
      for (int M : {50, 200}) {
        for (bool band_limit : {false, true}) {
          INFO("storage " << storage_name(st) << " gather " << (path == GatherPath::kAvx2 ? "avx2" : "portable")
                          << " M " << M << " band limit " << band_limit);
          SliceRequest rq = request({0.3, 0.5, 1}, M, 1.1 * 50 / M, "kb6");
          rq.gather = path;
          rq.band_limit = band_limit;
          const HalfSpectrum a = extract_slice(sp, rq, 1);
          for (int threads : {2, 3, 7}) {
            SliceProfile profile;
            rq.profile = &profile;
            const HalfSpectrum b = extract_slice(sp, rq, threads);
            rq.profile = nullptr;
            size_t differing = 0;
            for (size_t i = 0; i < a.count(); ++i) differing += !(a.data()[i] == b.data()[i]);
            CHECK(differing == 0);
            int units = 0, by_workers = 0;
            for (const SliceProfile::Thread& t : profile.threads) {
              units += t.units;
              if (!t.caller) by_workers += t.units;
            }
            CHECK(units == (M == 50 ? 4 : 26));
            shared = shared || by_workers > 0;
          }
        }
      }
    }
  }
  if (!shared) WARN("no pool worker took a unit in any call: the machine may be overloaded");
}

TEST_CASE("slice extraction writes every element of A_0", "[slice]") {
  // A_0 starts unset (HalfSpectrum(M, kUninitialized)) and the walk, the
  // Nyquist row and column and column 0 must write all of it. Poisoned
  // memory: a HalfSpectrum of the same size filled with NaN and freed just
  // before the call is usually what the allocator hands the call's A_0
  // (glibc reuses a freed chunk of the same size); its address tells
  // whether it did. Through the SliceKernel overload, whose first heap
  // allocation is A_0.
  const Volume vol = random_volume({30, 26, 20}, {1, 1, 1}, 17);
  const Spectrum sp = build_spectrum(vol, "cubic", 0.2);
  const SliceKernel kernel = sp.slice_kernel(parse_kernel("cubic"));
  int poisoned = 0;
  for (int M : {50, 200}) {
    for (bool band_limit : {false, true}) {
      for (int threads : {1, 2}) {
        INFO("M " << M << " band limit " << band_limit << " threads " << threads);
        SliceRequest rq = request({0.3, 0.5, 1}, M, 1.1 * 50 / M, "cubic");
        rq.band_limit = band_limit;
        const cfloat* poison = nullptr;
        {
          HalfSpectrum p(M, kUninitialized);
          std::fill(p.data(), p.data() + p.count(), cfloat(std::nanf(""), std::nanf("")));
          poison = p.data();
        }
        const HalfSpectrum out = extract_slice(kernel, rq, threads);
        poisoned += out.data() == poison;
        size_t unset = 0;
        for (size_t i = 0; i < out.count(); ++i)
          unset += std::isnan(out.data()[i].real()) || std::isnan(out.data()[i].imag());
        CHECK(unset == 0);
      }
    }
  }
  // (An allocator that does not reuse it, e.g. a sanitizer's quarantine,
  // leaves the check without poison: said, not failed.)
  if (poisoned == 0) WARN("the allocator never reused the poisoned block: the check above is vacuous here");
}

TEST_CASE("the AVX2 gather equals the portable reference to float rounding", "[slice][simd]") {
  // Both gathers share the tap positions and weights bit for bit and sum the
  // same W^3 products sum_n w_x w_y w_z raw[n] in a different order, the
  // AVX2 one with fused multiply-adds. Each path's float error is at most
  // gamma_n sum |w_x w_y w_z| |raw[n]| scale (Higham's bound for a nested sum
  // of depth n: three products, W-term sums per axis, the decoding map,
  // n = 3 W + 4, gamma_n = n u / (1 - n u), u = 2^-24), so the two differ by
  // at most twice that. |raw| scale is |F| for float and half and at most
  // |F| + |offset| for int16 (raw = (F - offset) / scale). The bound is
  // formed with the exact kernel values (kernel_value), which the tap
  // polynomials match to < 1e-6 of k(0) (KB) and ~0.3 e^-beta (ES): a margin
  // of 2 covers that. Checked on every interior sample of random oblique
  // views (the Nyquist row and column and column 0 are averages of two).
  if (!gather_available(GatherPath::kAvx2)) {
    WARN("this CPU lacks AVX2, FMA or F16C: only the portable gather exists here");
    return;
  }
  const Volume vol = random_volume({20, 18, 16}, {1, 1, 1.5}, 31);
  std::mt19937 rng(32);
  std::normal_distribution<double> gauss;
  const int M = 32;
  const double pixel = 0.9;
  int checked = 0, differing = 0;
  for (const char* kname : {"nearest", "linear", "cubic", "bspline", "kb4", "kb5", "kb6", "kb7", "kb8", "es4",
                            "es5", "es6", "es7", "es8"}) {
    for (SpectrumStorage st : {SpectrumStorage::kFloat32, SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
      const Spectrum sp = build_spectrum(vol, kname, 0.2, st);
      const KernelSpec kernel = sp.resolve(parse_kernel(kname));
      const int W = kernel.width;
      const double gamma = (3 * W + 4) * 0x1p-24 / (1 - (3 * W + 4) * 0x1p-24);
      const double offset = std::abs(sp.stored().offset());
      const auto& P = sp.padded_dims();
      const auto& s = sp.spacing();
      const double scale = sp.voxel_volume() / (pixel * pixel);
      for (int view = 0; view < 2; ++view) {
        SliceRequest rq = request({gauss(rng), gauss(rng), gauss(rng)}, M, pixel, kname);
        rq.band_limit = view == 0;
        rq.gather = GatherPath::kPortable;
        const HalfSpectrum ref = extract_slice(sp, rq);
        rq.gather = GatherPath::kAvx2;
        const HalfSpectrum simd = extract_slice(sp, rq);
        for (int k2 = 0; k2 < M; ++k2) {
          if (k2 == M / 2) continue;
          const int m2 = k2 < M / 2 ? k2 : k2 - M;
          for (int k1 = 1; k1 < M / 2; ++k1) {
            double kappa[3];
            bool inside = true;
            for (int i = 0; i < 3; ++i) {
              kappa[i] = P[i] * s[i] * (k1 * rq.basis.u[i] + m2 * rq.basis.v[i]) / (M * pixel);
              inside = inside && std::abs(kappa[i]) <= 0.5 * P[i];
            }
            if (rq.band_limit && !inside) continue;
            // sum over the W^3 taps n0 + j, n0 = floor(kappa - W/2) + 1.
            double abs_sum = 0;
            int n0[3];
            for (int i = 0; i < 3; ++i) n0[i] = static_cast<int>(std::floor(kappa[i] - 0.5 * W)) + 1;
            for (int jz = 0; jz < W; ++jz)
              for (int jy = 0; jy < W; ++jy)
                for (int jx = 0; jx < W; ++jx) {
                  const double w = std::abs(kernel_value(kernel, kappa[0] - n0[0] - jx) *
                                            kernel_value(kernel, kappa[1] - n0[1] - jy) *
                                            kernel_value(kernel, kappa[2] - n0[2] - jz));
                  abs_sum += w * (std::abs(sp.at(n0[0] + jx, n0[1] + jy, n0[2] + jz)) + offset);
                }
            const double bound = 2 * 2 * gamma * abs_sum * scale;
            const double diff = std::abs(std::complex<double>(simd(k1, k2)) - std::complex<double>(ref(k1, k2)));
            if (diff > bound) {
              FAIL_CHECK(kname << " " << storage_name(st) << " sample (" << k1 << ", " << m2 << "): |diff| "
                               << diff << " > bound " << bound);
            }
            ++checked;
            differing += diff > 0;
          }
        }
      }
    }
  }
  std::printf("AVX2 vs portable gather: %d samples checked, %d differ in some bit\n", checked, differing);
  CHECK(checked > 10000);
  CHECK(differing > 0);  // the paths really are two (a dispatch to one code would agree exactly)
}

TEST_CASE("slice extraction rejects bad input", "[slice][invalid]") {
  const Volume vol = random_volume({12, 12, 12}, {1, 1, 1}, 17);
  const Spectrum sp = build_spectrum(vol, "cubic", 0.2);
  SliceRequest rq = request({1, 1, 1}, 16, 1.0, "cubic");
  CHECK_NOTHROW(extract_slice(sp, rq));
  for (int M : {15, 0, -4, 1}) {
    rq.size = M;
    CHECK_THROWS_WITH(extract_slice(sp, rq), Catch::Contains("size"));
  }
  rq.size = 16;
  for (double s : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    rq.pixel = s;
    CHECK_THROWS_WITH(extract_slice(sp, rq), Catch::Contains("pixel"));
  }
  rq.pixel = 1.0;
  for (const char* k : {"kb6", "bspline", "cubic+pre", "es4"}) {
    rq.kernel = parse_kernel(k);
    CHECK_THROWS_WITH(extract_slice(sp, rq), Catch::Contains(k) && Catch::Contains("not supported"));
    CHECK_THROWS_AS(sample_spectrum(sp, rq.kernel, 0, 0, 0), Error);
  }
  for (const char* k : {"nearest", "linear", "kb8-pre"}) {  // same (unit) weight: supported
    rq.kernel = parse_kernel(k);
    CHECK_NOTHROW(extract_slice(sp, rq));
  }
  const Spectrum kb = build_spectrum(vol, "kb6", 0.2);
  rq.kernel = parse_kernel("kb8");
  CHECK_THROWS_WITH(extract_slice(kb, rq), Catch::Contains("kb8"));
  rq.kernel = parse_kernel("cubic");
  rq.basis.u = {2, 0, 0};
  CHECK_THROWS_WITH(extract_slice(sp, rq), Catch::Contains("orthonormal"));
  CHECK_THROWS_AS(parse_kernel("bicubic"), Error);
  CHECK_THROWS_AS(sample_spectrum(sp, parse_kernel("cubic"), std::nan(""), 0, 0), Error);
}

TEST_CASE("band limit: zero outside the fundamental cell, periodic DFT inside", "[slice]") {
  // With band_limit (the default) every sample whose index has |kappa_i| >
  // P_i / 2 in some axis is zero and every other one equals the periodic
  // slice. Pixels at half the voxel spacing put half of each axis of the slice
  // outside the cell, so both sets are large; exact equality inside (same code
  // path, same float operations).
  const Volume vol = random_volume({20, 16, 12}, {1.0, 1.0, 2.0}, 21);
  const Spectrum sp = build_spectrum(vol, "cubic", 0.2);
  SliceRequest periodic = request({1, 0.7, 0.4}, 40, 0.5, "cubic");
  SliceRequest limited = periodic;
  limited.band_limit = true;
  const HalfSpectrum a = extract_slice(sp, periodic), b = extract_slice(sp, limited);
  const auto& P = sp.padded_dims();
  const auto& s = sp.spacing();
  const int M = 40;
  int zeros = 0, kept = 0;
  for (int k2 = 0; k2 < M; ++k2)
    for (int k1 = 1; k1 < M / 2; ++k1) {  // off the self-conjugate and Nyquist columns
      if (k2 == M / 2) continue;
      const int m2 = k2 < M / 2 ? k2 : k2 - M;
      bool in = true;
      for (int i = 0; i < 3; ++i) {
        const double kappa = P[i] * s[i] * (k1 * limited.basis.u[i] + m2 * limited.basis.v[i]) / (M * 0.5);
        in = in && std::abs(kappa) <= 0.5 * P[i];
      }
      if (in) {
        ++kept;
        CHECK(b(k1, k2) == a(k1, k2));
      } else {
        ++zeros;
        CHECK(b(k1, k2) == cfloat(0.f, 0.f));
        CHECK(std::abs(a(k1, k2)) > 0.f);
      }
    }
  CHECK(zeros > 100);
  CHECK(kept > 100);
}

TEST_CASE("every sample lands where the header's formula puts it, bit for bit", "[slice]") {
  // extract_slice writes A_0 = (sx sy sz / s^2) (-1)^(m1 + m2) S(m) into the
  // rows as it gathers, with the Nyquist row and column and column 0 as
  // averages (slice_extractor.h). Rebuilt here from sample_spectrum (the same
  // tap code, kappa formed by the same double operations m2 b + m1 a, the
  // band limit applied by the test) with the same float operations, every
  // element must agree exactly: sizes whose last column block holds m1 = M/2
  // with others (M = 50, 34) or alone (M = 32), both gathers, 1 and 3 threads.
  const Volume vol = random_volume({19, 16, 13}, {1.0, 0.9, 1.2}, 41);
  const Spectrum sp = build_spectrum(vol, "cubic", 0.2);
  const auto& P = sp.padded_dims();
  const auto& s = sp.spacing();
  for (GatherPath path : {GatherPath::kPortable, GatherPath::kAvx2}) {
    if (!gather_available(path)) continue;
    for (int M : {32, 34, 50}) {
      for (bool limit : {false, true}) {
        SliceRequest rq = request({0.6, -0.5, 1}, M, limit ? 0.6 : 1.1, "linear");
        rq.band_limit = limit;
        rq.gather = path;
        const int h = M / 2;
        double a[3], b[3];
        for (int i = 0; i < 3; ++i) {
          const double f = P[i] * s[i] / (M * rq.pixel);
          a[i] = f * rq.basis.u[i];
          b[i] = f * rq.basis.v[i];
        }
        int outside = 0;
        auto S = [&](int m1, int m2) {
          double k[3];
          bool in = true;
          for (int i = 0; i < 3; ++i) {
            k[i] = double(m2) * b[i] + m1 * a[i];
            in = in && std::abs(k[i]) <= 0.5 * P[i] * (1 + 1e-9);
          }
          if (limit && !in) {
            ++outside;
            return cfloat(0.f, 0.f);
          }
          return sample_spectrum(sp, rq.kernel, k[0], k[1], k[2], path);
        };
        const float scale = static_cast<float>(sp.voxel_volume() / (rq.pixel * rq.pixel));
        HalfSpectrum want(M);
        for (int k2 = 0; k2 < M; ++k2) {
          const int m2 = k2 < h ? k2 : k2 - M;
          for (int k1 = 0; k1 < h; ++k1) {
            const cfloat x = k2 == h ? 0.5f * (S(k1, h) + S(k1, -h)) : S(k1, m2);
            want(k1, k2) = ((k1 + k2) & 1 ? -scale : scale) * x;
          }
          const cfloat x = k2 == h ? cfloat(S(h, h).real(), 0.f) : 0.5f * (S(h, m2) + std::conj(S(h, -m2)));
          want(h, k2) = ((h + k2) & 1 ? -scale : scale) * x;
        }
        for (int k2 = 0; k2 <= h; ++k2) {
          const int p = (M - k2) % M;
          const cfloat x = 0.5f * (want(0, k2) + std::conj(want(0, p)));
          want(0, k2) = x;
          want(0, p) = std::conj(x);
        }
        if (limit) CHECK(outside > 50);
        for (int threads : {1, 3}) {
          INFO("M " << M << " band limit " << limit << " threads " << threads << " avx2 "
                    << (path == GatherPath::kAvx2));
          const HalfSpectrum got = extract_slice(sp, rq, threads);
          int wrong = 0;
          for (int k2 = 0; k2 < M; ++k2)
            for (int k1 = 0; k1 <= h; ++k1) wrong += !(got(k1, k2) == want(k1, k2));
          CHECK(wrong == 0);
        }
      }
    }
  }
}
