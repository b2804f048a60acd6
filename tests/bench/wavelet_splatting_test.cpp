// Wavelet splatting baseline (bench/baselines/wavelet_splatting.h) against
// brute force: the 3-D DWT against its own inverse, the analytic footprints
// against numerical line integrals of the basis functions, the whole
// pipeline against ray sums through the continuous model the wavelet
// represents (box field for Haar, trilinear interpolant for spline2), the
// DC sum rule, and the phantom against its exact projection and FVR.

#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "bench/baselines/wavelet_splatting.h"
#include "common/error.h"
#include "render/image_metrics.h"
#include "server/phantom.h"
#include "render/offline_render.h"

using namespace fwvr;

using fwvr::testing::random_volume;

namespace {


// A smooth blob (Gaussian) in a volume, zero beyond radius 0.45 N: smooth
// data that is not piecewise constant, with exact zeros near the faces.
Volume blob_volume(int n) {
  Volume v;
  v.dims = {n, n, n};
  v.data.assign(v.voxel_count(), 0.f);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const double x = i - n / 2 + 0.3, y = j - n / 2 - 0.2, z = k - n / 2;
        const double r2 = (x * x + 0.7 * y * y + 1.3 * z * z) / (n * n);
        if (r2 < 0.45 * 0.45) v.at(i, j, k) = static_cast<float>(std::exp(-r2 / 0.04) * 2.0);
      }
  return v;
}

double max_abs(const std::vector<float>& a) {
  double m = 0;
  for (float x : a) m = std::max(m, static_cast<double>(std::abs(x)));
  return m;
}

// Synthesis phi and psi (uncentred), straight from the two-scale relations
// psi(y) = sqrt2 sum_m g[m] phi(2y - m) with phi the box [0, 1) (Haar) or
// the hat N_2 on [-1, 1] (spline2): the brute-force side of the footprints.
double phi_1d(Wavelet w, double y) {
  if (w == Wavelet::kHaar) return (y >= 0 && y < 1) ? 1.0 : 0.0;
  return std::max(0.0, 1.0 - std::abs(y));
}
double psi_1d(Wavelet w, double y) {
  static const Filter1D g_haar = filter_taps(Wavelet::kHaar).g;
  static const Filter1D g_spline = filter_taps(Wavelet::kSpline2).g;
  const Filter1D& g = w == Wavelet::kHaar ? g_haar : g_spline;
  double s = 0;
  for (size_t i = 0; i < g.taps.size(); ++i) s += g.taps[i] * phi_1d(w, 2 * y - (g.first + static_cast<int>(i)));
  return std::sqrt(2.0) * s;
}
// Centred prototypes: phi centred on o (Haar 1/2, spline2 0), psi on 1/2 for both.
double beta_1d(Wavelet w, bool high, double y) {
  const double o = w == Wavelet::kHaar ? 0.5 : 0.0;
  return high ? psi_1d(w, y + 0.5) : phi_1d(w, y + o);
}

// Line integral of the level-J prototype b(x) = prod_i beta(x_i / (2^J s_i))
// along d through q1 u + q2 v, by the midpoint rule with `steps` samples
// over the support's diameter.
double prototype_line_integral(Wavelet w, int band, int J, const std::array<double, 3>& s,
                               const ViewBasis& vb, double q1, double q2, int steps) {
  const double sc = std::ldexp(1.0, J);
  const double reach = 1.6 * sc * std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]) * 1.5;
  const double dt = 2 * reach / steps;
  double sum = 0;
  for (int n = 0; n < steps; ++n) {
    const double t = -reach + (n + 0.5) * dt;
    const Vec3 x = q1 * vb.u + q2 * vb.v + t * vb.d;
    double val = 1;
    for (int i = 0; i < 3 && val != 0; ++i) val *= beta_1d(w, (band >> i) & 1, x[i] / (sc * s[i]));
    sum += val;
  }
  return sum * dt;
}

// Continuous model of the volume: f(x) = sum_n a0[n] prod_i phi(t_i - n_i + o),
// t_i = x_i / s_i + N_i / 2; box (nearest voxel) for Haar, trilinear for spline2.
double model_value(const Volume& v, Wavelet w, const Vec3& x) {
  double t[3];
  for (int i = 0; i < 3; ++i) t[i] = x[i] / v.spacing[i] + v.dims[i] / 2;
  if (w == Wavelet::kHaar) {
    int n[3];
    for (int i = 0; i < 3; ++i) {
      n[i] = static_cast<int>(std::floor(t[i] + 0.5));
      if (n[i] < 0 || n[i] >= v.dims[i]) return 0;
    }
    return v.at(n[0], n[1], n[2]);
  }
  int n[3];
  double f[3];
  for (int i = 0; i < 3; ++i) {
    n[i] = static_cast<int>(std::floor(t[i]));
    f[i] = t[i] - n[i];
  }
  double s = 0;
  for (int c = 0; c < 8; ++c) {
    const int a = n[0] + (c & 1), b = n[1] + ((c >> 1) & 1), e = n[2] + ((c >> 2) & 1);
    if (a < 0 || b < 0 || e < 0 || a >= v.dims[0] || b >= v.dims[1] || e >= v.dims[2]) continue;
    s += v.at(a, b, e) * ((c & 1) ? f[0] : 1 - f[0]) * (((c >> 1) & 1) ? f[1] : 1 - f[1]) *
         (((c >> 2) & 1) ? f[2] : 1 - f[2]);
  }
  return s;
}

// Ray sums of the continuous model under the geometry convention (midpoint
// rule, step `dt` world units).
Image model_projection(const Volume& v, Wavelet w, const ViewBasis& vb, int M, double pixel, double dt) {
  Image img(M, M);
  double reach = 0;
  for (int i = 0; i < 3; ++i) reach += (v.dims[i] / 2 + 2) * v.spacing[i];
  const int steps = static_cast<int>(std::ceil(2 * reach / dt));
  for (int r = 0; r < M; ++r)
    for (int c = 0; c < M; ++c) {
      const Vec3 q = ((c - M / 2) * pixel) * vb.u + ((r - M / 2) * pixel) * vb.v;
      double sum = 0;
      for (int n = 0; n < steps; ++n) sum += model_value(v, w, q + (-reach + (n + 0.5) * dt) * vb.d);
      img.at(c, r) = static_cast<float>(sum * dt);
    }
  return img;
}

double image_sum(const Image& img) {
  double s = 0;
  for (float p : img.pixels) s += p;
  return s;
}

}  // namespace

TEST_CASE("3-D DWT reconstructs: Haar exactly, spline2 up to the 41-tap truncation", "[ws]") {
  const Volume v = random_volume({20, 17, 23}, {1, 1, 1}, 7);  // odd and non-dyadic sizes
  const double peak = max_abs(v.data);
  for (int J : {1, 2, 3}) {
    const auto haar = wavelet_reconstruct_3d(wavelet_decompose_3d(v, Wavelet::kHaar, J));
    REQUIRE(haar.size() == v.data.size());
    double e = 0;
    for (size_t i = 0; i < haar.size(); ++i) e = std::max(e, std::abs(haar[i] - static_cast<double>(v.data[i])));
    // Float storage of each level's subbands: a few ulps per level (measured <= 2.4e-7).
    CHECK(e / peak < 1e-6);

    double e41 = 0, e201 = 0;
    const auto s41 = wavelet_reconstruct_3d(wavelet_decompose_3d(v, Wavelet::kSpline2, J, 41));
    const auto s201 = wavelet_reconstruct_3d(wavelet_decompose_3d(v, Wavelet::kSpline2, J, 201));
    for (size_t i = 0; i < v.data.size(); ++i) {
      e41 = std::max(e41, std::abs(s41[i] - static_cast<double>(v.data[i])));
      e201 = std::max(e201, std::abs(s201[i] - static_cast<double>(v.data[i])));
    }
    std::printf("DWT PR J=%d: haar %.2e, spline2 41 taps %.2e, 201 taps %.2e (max abs / peak)\n", J,
                e / peak, e41 / peak, e201 / peak);
    // 41 taps drop dual taps below 8.6e-7 (wavelet_filters.h): measured
    // 1.1e-6 of the peak for J = 1..3 (the first level dominates).
    CHECK(e41 / peak < 5e-6);
    // With 201 taps the truncation is below float rounding: only rounding remains.
    CHECK(e201 / peak < 1e-6);
  }
}

TEST_CASE("analytic footprints match line integrals of the basis functions", "[ws]") {
  const ViewBasis vb = make_view_basis({1.0, 0.7, 0.4});
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2}) {
    Volume v = random_volume({16, 16, 16}, {1.0, 1.2, 0.8}, 3);  // anisotropic spacing
    WaveletSplattingOptions o;
    o.wavelet = w;
    o.levels = 2;
    const WaveletSplatter ws(v, o);
    const FootprintTables ft = ws.footprints(vb, 1.0);
    for (int band : {0, 3, 7}) {
      double max_t = 0, err = 0, l1 = 0, l1_err = 0;
      // Every 3rd table sample of the central region (the support and its rim).
      const int L = ft.size;
      for (int r = L / 8; r < L - L / 8; r += 3)
        for (int c = L / 8; c < L - L / 8; c += 3) {
          const double q1 = (c - L / 2) * ft.spacing, q2 = (r - L / 2) * ft.spacing;
          const double direct = prototype_line_integral(w, band, 2, v.spacing, vb, q1, q2, 4000);
          const double table = ft.table[band][static_cast<size_t>(r) * L + c];
          max_t = std::max(max_t, std::abs(direct));
          err = std::max(err, std::abs(table - direct));
          l1 += std::abs(direct);
          l1_err += std::abs(table - direct);
        }
      std::printf("footprint %s band %d: max err %.2e, mean err %.2e (relative to max |T|, L=%d)\n",
                  wavelet_name(w).c_str(), band, err / max_t, l1_err / l1, L);
      // The table is the band-limited footprint (frequencies up to 1/(2 delta),
      // delta = 1/4 voxel here): the box's FT (sinc) decays as 1/w, so Haar
      // tables ring at the footprint's kinks; the hat (sinc^2) is smoother.
      // Measured (max, mean relative): Haar band 0 1.5 %, 1.1 %; band 3 6 %,
      // 4.6 %; band 7 9 %, 7.5 %; spline2 <= 0.33 %, 0.17 %. The image-level
      // effect is far smaller (next test: 0.05-0.1 % NRMSE).
      if (w == Wavelet::kHaar) {
        CHECK(err / max_t < 0.12);
        CHECK(l1_err / l1 < 0.10);
      } else {
        CHECK(err / max_t < 0.005);
        CHECK(l1_err / l1 < 0.0025);
      }
    }
  }
}

TEST_CASE("WS image equals ray sums of the wavelet's continuous model", "[ws]") {
  // Full-detail WS = X-ray of sum_n a0[n] Phi_{0,n}: the box field (Haar) or
  // the trilinear interpolant (spline2) of the voxels, by perfect
  // reconstruction. Brute force: midpoint rule along each ray, step 0.01.
  const Volume v = blob_volume(16);
  const ViewBasis vb = make_view_basis({1.0, 0.45, 0.3});
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2}) {
    const Image ref = model_projection(v, w, vb, 32, 1.0, 0.01);
    for (int J : {1, 2}) {
      WaveletSplattingOptions o;
      o.wavelet = w;
      o.levels = J;
      const WaveletSplatter ws(v, o);
      const SplatResult res = ws.render(vb, 32, 1.0);
      REQUIRE(res.stages.size() == static_cast<size_t>(J + 1));
      const double e = nrmse(res.image(), ref);
      std::printf("WS vs model ray sums %s J=%d: nrmse %.2e\n", wavelet_name(w).c_str(), J, e);
      // Footprint quadrature (table band limit + bilinear reading): measured
      // Haar 5.3e-4 (J=1), 9.9e-4 (J=2); spline2 0.9e-4, 1.4e-4 NRMSE.
      CHECK(e < (w == Wavelet::kHaar ? 2e-3 : 4e-4));
    }
  }
}

TEST_CASE("WS sum rule: image sum x s^2 = voxel sum x voxel volume, at every stage", "[ws]") {
  const Volume v = voxelise_phantom({32, 32, 32});
  double voxel_sum = 0;
  for (float x : v.data) voxel_sum += x;
  const double mass = voxel_sum * v.voxel_volume();
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2}) {
    WaveletSplattingOptions o;
    o.wavelet = w;
    o.levels = 3;
    const WaveletSplatter ws(v, o);
    const double pixel = 0.75;  // not the voxel spacing
    const SplatResult res = ws.render(make_view_basis({0.3, 1.0, -0.6}), 96, pixel);
    for (const SplatStage& st : res.stages) {
      const double rel = image_sum(st.image) * pixel * pixel / mass - 1;
      std::printf("sum rule %s stage level %d%s: %.2e\n", wavelet_name(w).c_str(), st.level,
                  st.approximation ? " (approx)" : "", rel);
      // Details integrate to zero (psi has zero mean), so every stage holds the
      // mass; the pixel sum is a quadrature (pixel pitch) of the footprints'
      // integrals: measured |rel| <= 8.1e-4 (Haar), 3.7e-4 (spline2, the
      // coarse approximation stage).
      CHECK(std::abs(rel) < 2e-3);
    }
  }
}

TEST_CASE("WS of the voxelised phantom against its exact projection and FVR", "[ws]") {
  const int N = 64;
  const Volume v = voxelise_phantom({N, N, N});
  const auto ellipsoids = head_phantom();
  for (Vec3 d : {Vec3{1, 0, 0}, Vec3{1.0, 0.6, 0.35}}) {
    const ViewBasis vb = make_view_basis(d);
    const Image exact = project_smoothed_phantom(ellipsoids, v.dims, vb, N, 1.0);
    RenderOptions ro;
    ro.phantom_size = N;
    ro.direction = d;
    ro.size = N;
    ro.pixel = 1.0;
    const Image fvr = render_offline(ro).image;
    const double e_fvr = nrmse(fvr, exact);
    for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2}) {
      WaveletSplattingOptions o;
      o.wavelet = w;
      o.levels = 2;
      const WaveletSplatter ws(v, o);
      const Image img = ws.render(vb, N, 1.0).image();
      const double e_exact = nrmse(img, exact), e_vs_fvr = nrmse(img, fvr);
      std::printf("phantom 64 d=(%.2f,%.2f,%.2f) %s: WS vs exact %.2e, WS vs FVR %.2e, FVR vs exact %.2e\n",
                  d.x, d.y, d.z, wavelet_name(w).c_str(), e_exact, e_vs_fvr, e_fvr);
      // The WS image is the X-ray of the box / trilinear model of the voxels,
      // the reference that of the smoothed field they sample. Measured:
      // oblique 0.9 % (Haar), 1.2 % (spline2); axis-aligned spline2 0.6 %,
      // Haar 4.2 %: there the footprints are boxes, whose band-limited tables
      // ring (Gibbs) at their edges; the Lanczos window (below) takes it to 0.7 %.
      const bool gibbs = w == Wavelet::kHaar && d.y == 0;
      CHECK(e_exact < (gibbs ? 0.05 : 0.02));
      // WS is at least as accurate as FVR at 64^3 (cubic, 20 % padding: 4-7 %
      // NRMSE of its own, dishing and aliasing); WS - FVR is FVR's error.
      CHECK(e_exact < e_fvr);
      CHECK(e_vs_fvr < e_fvr + e_exact);
      if (gibbs) {
        o.lanczos = true;
        const double e_l = nrmse(WaveletSplatter(v, o).render(vb, N, 1.0).image(), exact);
        std::printf("  haar axis-aligned with Lanczos window: WS vs exact %.2e\n", e_l);
        CHECK(e_l < 0.012);
      }
    }
  }
}

TEST_CASE("WS coefficient count depends on the data's smoothness", "[ws]") {
  const Volume phantom = voxelise_phantom({32, 32, 32});
  Volume noisy = phantom;
  std::mt19937 rng(11);
  std::normal_distribution<float> noise(0.f, 0.01f);
  for (float& x : noisy.data) x += noise(rng);
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2}) {
    WaveletSplattingOptions o;
    o.wavelet = w;
    o.levels = 2;
    // spline2's 41-tap duals leave every coefficient that their window reaches
    // non-zero (the true duals are infinite), so its "zero" is |c| <= 1e-5
    // (the phantom's peak is 1; float resolution of the data ~6e-8).
    if (w == Wavelet::kSpline2) o.zero_tolerance = 1e-5;
    const WaveletSplatter smooth(phantom, o), rough(noisy, o);
    std::printf("non-zero %s: phantom %zu, noisy %zu of %zu (dense)\n", wavelet_name(w).c_str(),
                smooth.nonzero_count(), rough.nonzero_count(), rough.dense_count());
    // Noise leaves no coefficient exactly zero; the phantom is zero outside the
    // head (and, for Haar, constant inside its ellipsoids).
    // (spline2: the expansive margins, which the duals' decay 0.52^n reaches
    // with |c| < 1e-5, drop for both volumes: measured 88k vs 135k of 766k.)
    if (w == Wavelet::kHaar) CHECK(rough.nonzero_count() == rough.dense_count());
    CHECK(smooth.nonzero_count() < 0.8 * rough.nonzero_count());
    CHECK(smooth.memory_bytes() == 8 * smooth.nonzero_count());
  }
}

TEST_CASE("WS refinement: full-detail images agree for every depth", "[ws]") {
  // Perfect reconstruction: the final image is the model's X-ray whatever J.
  const Volume v = blob_volume(24);
  const ViewBasis vb = make_view_basis({0.2, 1.0, 0.5});
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2}) {
    WaveletSplattingOptions o;
    o.wavelet = w;
    o.levels = 1;
    const Image ref = WaveletSplatter(v, o).render(vb, 40, 1.0).image();
    for (int J : {2, 3}) {
      o.levels = J;
      const SplatResult res = WaveletSplatter(v, o).render(vb, 40, 1.0);
      const double e = nrmse(res.image(), ref);
      const double e0 = nrmse(res.stages.front().image, ref);
      std::printf("%s J=%d vs J=1: final %.2e, approximation only %.2e\n", wavelet_name(w).c_str(), J, e, e0);
      // Only the footprint quadrature differs (tables of other depths): measured
      // Haar 0.06 % (J=2), 0.14 % (J=3); spline2 0.01 %, 0.06 %. The
      // approximation alone is far off (0.7-7 %).
      CHECK(e < (w == Wavelet::kHaar ? 0.004 : 0.002));
      CHECK(e0 > 5 * e);
    }
  }
}

TEST_CASE("WS refuses bad input", "[ws]") {
  const Volume v = random_volume({8, 8, 8}, {1, 1, 1}, 1);
  WaveletSplattingOptions o;
  o.wavelet = Wavelet::kCdf97;
  CHECK_THROWS_AS(WaveletSplatter(v, o), Error);
  o.wavelet = Wavelet::kHaar;
  o.levels = 0;
  CHECK_THROWS_AS(WaveletSplatter(v, o), Error);
  o.levels = 2;
  o.oversample = 6;
  CHECK_THROWS_AS(WaveletSplatter(v, o), Error);
  o.oversample = 8;
  const WaveletSplatter ws(v, o);
  const ViewBasis vb = make_view_basis({1, 0, 0});
  CHECK_THROWS_AS(ws.render(vb, 15, 1.0), Error);
  CHECK_THROWS_AS(ws.render(vb, 16, 0.0), Error);
  CHECK_THROWS_AS(ws.render(vb, 16, std::nan("")), Error);
  Volume empty;
  CHECK_THROWS_AS(WaveletSplatter(empty, o), Error);
}
