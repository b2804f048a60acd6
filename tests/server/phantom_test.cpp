#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include "common/error.h"
#include "common/geometry.h"
#include "server/phantom.h"

using namespace fwvr;

namespace {

std::array<double, 3> half_sizes(std::array<int, 3> dims) {
  return {dims[0] / 2.0, dims[1] / 2.0, dims[2] / 2.0};
}

// World point of pixel (c, r) under the geometry convention.
Vec3 pixel_point(const ViewBasis& b, int size, double pixel, double c, double r) {
  return ((c - size / 2) * pixel) * b.u + ((r - size / 2) * pixel) * b.v;
}

double density_at(const std::vector<Ellipsoid>& e, std::array<double, 3> h, Vec3 x) {
  return phantom_density(e, x.x / h[0], x.y / h[1], x.z / h[2]);
}

// Brute-force line integral of the piecewise-constant phantom along q + t d
// using only point membership: sample phantom_density every `step` voxels,
// locate every change of value between two samples by bisection (to 1e-11
// voxels) and integrate the constant pieces exactly. Misses only features a
// ray crosses within one step (grazing chords shorter than `step`) and sees
// one jump where a step holds two; either costs at most step * |jump|.
double ray_integral(const std::vector<Ellipsoid>& e, std::array<double, 3> h, Vec3 q, Vec3 d,
                    double t_max, double step) {
  auto f = [&](double t) { return density_at(e, h, q + t * d); };
  double total = 0.0;
  double t_piece = -t_max, value = f(-t_max);
  double t_prev = -t_max;
  for (double t = -t_max + step; t <= t_max + 0.5 * step; t += step) {
    const double ft = f(t);
    if (ft != value) {
      double lo = t_prev, hi = t;
      while (hi - lo > 1e-11) {
        const double mid = 0.5 * (lo + hi);
        (f(mid) == value ? lo : hi) = mid;
      }
      total += value * (hi - t_piece);
      t_piece = hi;
      value = ft;
    }
    t_prev = t;
  }
  return total + value * (t_prev - t_piece);
}

double total_mass(const std::vector<Ellipsoid>& e, std::array<int, 3> dims) {
  // sum rho (4/3) pi a b c hx hy hz: ellipsoid volume in world units (voxels).
  const auto h = half_sizes(dims);
  double m = 0.0;
  for (const Ellipsoid& el : e)
    m += el.density * 4.0 / 3.0 * std::numbers::pi * el.a * el.b * el.c * h[0] * h[1] * h[2];
  return m;
}

double total_abs_mass(const std::vector<Ellipsoid>& e, std::array<int, 3> dims) {
  std::vector<Ellipsoid> positive = e;
  for (Ellipsoid& el : positive) el.density = std::abs(el.density);
  return total_mass(positive, dims);
}

double image_sum(const Image& img) {
  double s = 0.0;
  for (float p : img.pixels) s += p;
  return s;
}

// rms(a - b) / max |b|.
double nrmse(const Image& a, const Image& b) {
  double e = 0.0, peak = 0.0;
  for (size_t n = 0; n < a.pixels.size(); ++n) {
    const double d = a.pixels[n] - b.pixels[n];
    e += d * d;
    peak = std::max(peak, std::abs(static_cast<double>(b.pixels[n])));
  }
  return std::sqrt(e / a.pixels.size()) / peak;
}

double max_abs_diff(const Image& a, const Image& b) {
  double m = 0.0;
  for (size_t n = 0; n < a.pixels.size(); ++n)
    m = std::max(m, std::abs(static_cast<double>(a.pixels[n]) - b.pixels[n]));
  return m;
}

// Plain sum of voxels along the axis `axis` (the view direction d = +-e_axis),
// times the spacing 1, laid out as the image pixels of that view with pixel 1
// (pixel (c, r) at a voxel centre because u and v are +-axes).
Image voxel_ray_sum(const Volume& vol, const ViewBasis& b, int axis, int size) {
  Image img(size, size);
  for (int r = 0; r < size; ++r)
    for (int c = 0; c < size; ++c) {
      const Vec3 q = pixel_point(b, size, 1.0, c, r);
      std::array<int, 3> idx{};
      for (int a = 0; a < 3; ++a) idx[a] = static_cast<int>(std::lround(q[a])) + vol.dims[a] / 2;
      double s = 0.0;
      for (int t = 0; t < vol.dims[axis]; ++t) {
        idx[axis] = t;
        bool in = true;
        for (int a = 0; a < 3; ++a) in = in && idx[a] >= 0 && idx[a] < vol.dims[a];
        if (in) s += vol.at(idx[0], idx[1], idx[2]);
      }
      img.at(c, r) = static_cast<float>(s);
    }
  return img;
}

}  // namespace

TEST_CASE("phantom table and densities follow docs/phantom.md", "[phantom]") {
  const auto hc = head_phantom(PhantomDensities::kHighContrast);
  const auto ks = head_phantom(PhantomDensities::kKakSlaney);
  const auto def = head_phantom();
  REQUIRE(hc.size() == 10);
  REQUIRE(ks.size() == 10);
  REQUIRE(def.size() == 10);
  // Table rows (exact decimal constants, compared exactly).
  CHECK(hc[0].a == 0.69);
  CHECK(hc[0].b == 0.92);
  CHECK(hc[0].c == 0.90);
  CHECK(hc[1].a == 0.6624);
  CHECK(hc[2].x0 == -0.22);
  CHECK(hc[2].z0 == -0.25);
  CHECK(hc[2].phi_deg == 108);
  CHECK(hc[3].phi_deg == 72);
  CHECK(hc[7].phi_deg == 90);
  CHECK(hc[7].x0 == 0.06);
  CHECK(hc[8].y0 == -0.105);
  CHECK(hc[8].z0 == 0.625);
  CHECK(hc[9].c == 0.10);
  const double rho_hc[] = {1.0, -0.8, -0.2, -0.2, 0.2, 0.2, 0.1, 0.1, 0.2, -0.2};
  const double rho_ks[] = {2.0, -0.98, -0.02, -0.02, 0.02, 0.02, 0.01, 0.01, 0.02, -0.02};
  for (int n = 0; n < 10; ++n) {
    CHECK(hc[n].density == rho_hc[n]);
    CHECK(ks[n].density == rho_ks[n]);
    CHECK(def[n].density == hc[n].density);  // high contrast is the default
    // Same geometry in both sets.
    CHECK(ks[n].a == hc[n].a);
    CHECK(ks[n].x0 == hc[n].x0);
    CHECK(ks[n].phi_deg == hc[n].phi_deg);
  }
  // Point densities (sums of overlapping ellipsoids), at points well away
  // from any boundary: brain at the origin (a + b), skull at x = 0.68
  // (inside a, outside b), inside j (a + b + j), centre of c (a + b + c),
  // outside the head.
  CHECK(phantom_density(hc, 0, 0, 0) == Approx(0.2));
  CHECK(phantom_density(ks, 0, 0, 0) == Approx(1.02));
  CHECK(phantom_density(hc, 0.68, 0, 0) == Approx(1.0));
  CHECK(phantom_density(ks, 0.68, 0, 0) == Approx(2.0));
  CHECK(phantom_density(hc, 0, 0.1, 0.625) == Approx(0.0).margin(1e-12));
  CHECK(phantom_density(ks, 0, 0.1, 0.625) == Approx(1.0));
  CHECK(phantom_density(hc, -0.22, 0, -0.25) == Approx(0.0).margin(1e-12));
  CHECK(phantom_density(ks, -0.22, 0, -0.25) == Approx(1.0));
  CHECK(phantom_density(hc, 0.95, 0, 0) == 0.0);
  CHECK(phantom_density(hc, 0, 0, 0.95) == 0.0);
}

TEST_CASE("analytic projection matches brute-force ray integration", "[phantom]") {
  // Every tested pixel: exact chord sum against the bisection-refined ray
  // integral of point membership (step 0.05 voxel). Away from grazing rays
  // the two agree to the bisection accuracy (1e-11 voxel per jump) and the
  // float storage of the pixel (values <= ~20, eps 6e-8 -> ~1e-6): measured
  // <= 8.5e-7; tolerance 1e-4. A grazing ray can lose at most
  // step * |jump| <= 0.05 * 1.0 (measured: one pixel of 2646, 9.2e-4);
  // allow that for at most 1 % of the tested pixels.
  const auto ph = head_phantom();
  struct Case {
    std::array<int, 3> dims;
    Vec3 d;
    double pixel;
  };
  const Case cases[] = {
      {{64, 64, 64}, {0, 0, 1}, 1.0},     {{64, 64, 64}, {1, 0, 0}, 1.0},  // paper's view
      {{64, 64, 64}, {1, 2, 3}, 1.0},     {{48, 64, 40}, {0, 1, 0}, 1.0},
      {{48, 64, 40}, {-0.4, 0.7, 0.2}, 1.3}, {{33, 50, 27}, {0.3, -0.2, 1}, 0.8},
  };
  for (const Case& cs : cases) {
    const ViewBasis b = make_view_basis(cs.d);
    const int size = 64;
    const Image img = project_phantom(ph, cs.dims, b, size, cs.pixel);
    const auto h = half_sizes(cs.dims);
    const double t_max =
        0.5 * std::sqrt(double(cs.dims[0]) * cs.dims[0] + double(cs.dims[1]) * cs.dims[1] +
                        double(cs.dims[2]) * cs.dims[2]) + 2.0;
    int tested = 0, loose = 0;
    double worst_tight = 0.0, worst = 0.0, peak = 0.0;
    for (int r = 1; r < size; r += 3)
      for (int c = 2; c < size; c += 3) {
        const double ref =
            ray_integral(ph, h, pixel_point(b, size, cs.pixel, c, r), b.d, t_max, 0.05);
        const double err = std::abs(img.at(c, r) - ref);
        ++tested;
        peak = std::max(peak, std::abs(ref));
        worst = std::max(worst, err);
        if (err > 1e-4)
          ++loose;
        else
          worst_tight = std::max(worst_tight, err);
      }
    INFO("dims " << cs.dims[0] << "x" << cs.dims[1] << "x" << cs.dims[2] << " d (" << cs.d.x
                 << "," << cs.d.y << "," << cs.d.z << "): worst " << worst << ", loose "
                 << loose << "/" << tested);
    std::printf("projection vs ray integration, dims %dx%dx%d d (%g,%g,%g): max err %.2e "
                "(peak %.1f), %d/%d pixels above 1e-4, max err of the others %.2e\n",
                cs.dims[0], cs.dims[1], cs.dims[2], cs.d.x, cs.d.y, cs.d.z, worst, peak, loose,
                tested, worst_tight);
    CHECK(peak > 5.0);  // the rays did cross the head
    CHECK(worst <= 0.05 * 1.0 + 1e-4);
    CHECK(loose <= tested / 100);
  }
}

TEST_CASE("analytic projection conserves mass", "[phantom]") {
  // sum(pixels) s^2 = sum rho (4/3) pi a b c hx hy hz once the image covers
  // the head. Pixels are point samples of a function that is continuous but
  // has sqrt edges (chord ~ sqrt(distance to the silhouette)), so the sum is
  // a 2-D lattice sum whose error (Poisson summation) decays like R^-1.5 per
  // ellipsoid, R its radius in pixels, and oscillates with R. The head is
  // mostly the difference of two large ellipsoids (a: +1, b: -0.8), so the
  // error is judged relative to sum |rho| V (6x the net mass). Measured at
  // R ~ 20-30 px: <= 5e-4 plain, <= 5e-5 with 3x3 supersampling, <= 2e-4 with
  // 3x3 at s = 1.5 (R ~ 15 px), <= 1.1e-4 plain at 128^3 (R ~ 60 px).
  // Tolerances 2-4x those. The smoothed phantom has the same mass (the 343
  // weights sum to one), so the same tolerance holds for it.
  const auto ph = head_phantom();
  for (const std::array<int, 3> dims :
       {std::array<int, 3>{64, 64, 64}, {48, 64, 40}, {128, 128, 128}}) {
    const double mass = total_mass(ph, dims), abs_mass = total_abs_mass(ph, dims);
    const bool large = dims[0] == 128;
    for (const Vec3 d : {Vec3{0, 0, 1}, Vec3{1, 0, 0}, Vec3{1, 2, 3}, Vec3{-0.5, 0.3, 0.1}}) {
      const ViewBasis b = make_view_basis(d);
      // Size 2 max(N) at pixel 1 covers the head in every direction (radius
      // <= 0.92 sqrt(3) max(N)/2 < max(N)).
      const int size = 2 * std::max(dims[0], std::max(dims[1], dims[2]));
      auto err = [&](const Image& img, double s) {
        return (image_sum(img) * s * s - mass) / abs_mass;
      };
      const double e_plain = err(project_phantom(ph, dims, b, size, 1.0), 1.0);
      const double e_smooth = err(project_smoothed_phantom(ph, dims, b, size, 1.0), 1.0);
      std::printf("mass rule dims %dx%dx%d d (%g,%g,%g): err / sum|rho|V plain %.2e, "
                  "smoothed %.2e",
                  dims[0], dims[1], dims[2], d.x, d.y, d.z, e_plain, e_smooth);
      if (large) {
        std::printf("\n");
        CHECK(std::abs(e_plain) < 3e-4);
        CHECK(std::abs(e_smooth) < 3e-4);
        continue;
      }
      const double e_super = err(project_phantom(ph, dims, b, size, 1.0, 3), 1.0);
      const double e_coarse = err(project_phantom(ph, dims, b, size * 2 / 3, 1.5, 3), 1.5);
      std::printf(", 3x3 %.2e, 3x3 at s = 1.5 %.2e\n", e_super, e_coarse);
      CHECK(std::abs(e_plain) < 1e-3);
      CHECK(std::abs(e_smooth) < 1e-3);
      CHECK(std::abs(e_super) < 2e-4);
      CHECK(std::abs(e_coarse) < 5e-4);
    }
  }
}

TEST_CASE("ellipsoid orientation and position in the image", "[phantom]") {
  // One ellipsoid, semi-axes (0.5, 0.15, 0.1), centre (0.2, -0.1, 0), seen
  // along +z. Its image must be centred at (M/2 + x0.u, M/2 + x0.v) (x0 in
  // world units) and its long axis must lie along (e.u, e.v) with
  // e = (cos phi, sin phi, 0): rotation counter-clockwise from +x about +z.
  // Second moments: a uniform ellipsoid has E[x^2] = a^2/5 along each
  // semi-axis, and so has its projection; 4x4 supersampling convolves the
  // image with the sub-sample comb, adding its variance (1 - 1/16)/12 px^2 on
  // both axes. Tolerances: the moments are point-sample sums over ~1500
  // pixels of a function with sqrt edges, measured errors <= 1.5e-3 px for
  // the centroid, <= 1e-4 rad for the axis, <= 9e-4 relative for the
  // eigenvalue ratio; tolerances 5e-3 px, 1e-3 rad, 2e-3.
  const std::array<int, 3> dims{64, 64, 64};
  const int size = 64;
  const ViewBasis b = make_view_basis({0, 0, 1});
  for (const double phi : {30.0, -30.0, 108.0, 72.0}) {
    const std::vector<Ellipsoid> e{{0.5, 0.15, 0.1, 0.2, -0.1, 0.0, phi, 1.0}};
    const Image img = project_phantom(e, dims, b, size, 1.0, 4);
    double m0 = 0, mc = 0, mr = 0;
    for (int r = 0; r < size; ++r)
      for (int c = 0; c < size; ++c) {
        m0 += img.at(c, r);
        mc += c * img.at(c, r);
        mr += r * img.at(c, r);
      }
    const double cc = mc / m0, cr = mr / m0;
    double m20 = 0, m02 = 0, m11 = 0;
    for (int r = 0; r < size; ++r)
      for (int c = 0; c < size; ++c) {
        m20 += (c - cc) * (c - cc) * img.at(c, r);
        m02 += (r - cr) * (r - cr) * img.at(c, r);
        m11 += (c - cc) * (r - cr) * img.at(c, r);
      }
    const Vec3 centre{0.2 * 32, -0.1 * 32, 0.0};
    CHECK(cc == Approx(size / 2 + dot(centre, b.u)).margin(5e-3));
    CHECK(cr == Approx(size / 2 + dot(centre, b.v)).margin(5e-3));
    const double rad = phi * std::numbers::pi / 180.0;
    const Vec3 axis{std::cos(rad), std::sin(rad), 0.0};
    const double expected = std::atan2(dot(axis, b.v), dot(axis, b.u));
    const double measured = 0.5 * std::atan2(2 * m11, m20 - m02);
    // Axis directions are defined modulo pi.
    double diff = std::remainder(measured - expected, std::numbers::pi);
    INFO("phi " << phi << ": image axis " << measured << " rad, expected " << expected);
    CHECK(std::abs(diff) < 1e-3);
    const double tr = m20 + m02, det = m20 * m02 - m11 * m11;
    const double l1 = 0.5 * tr + std::sqrt(0.25 * tr * tr - det), l2 = tr - l1;
    const double comb = (1.0 - 1.0 / 16) / 12;
    const double a_px = 0.5 * 32, b_px = 0.15 * 32;
    const double ratio = (a_px * a_px / 5 + comb) / (b_px * b_px / 5 + comb);
    std::printf("orientation phi %g: centroid err (%.1e, %.1e) px, axis err %.1e rad, "
                "moment ratio %.4f (expected %.4f)\n",
                phi, cc - (size / 2 + dot(centre, b.u)), cr - (size / 2 + dot(centre, b.v)), diff,
                l1 / l2, ratio);
    CHECK(l1 / m0 == Approx(a_px * a_px / 5 + comb).epsilon(2e-3));
    CHECK(l1 / l2 == Approx(ratio).epsilon(2e-3));
  }
}

TEST_CASE("voxeliser equals the brute-force B-spline sum of point samples", "[phantom]") {
  // V(i,j,k) = sum_{a,b,c} w_a w_b w_c f(x_i + a/2, y_j + b/2, z_k + c/2)
  // evaluated directly with phantom_density on an odd/even anisotropic grid.
  // Same membership arithmetic, so the only difference is summation order and
  // float storage: tolerance 1e-6 (values <= 1, float eps 6e-8, 343 terms).
  const auto ph = head_phantom(PhantomDensities::kKakSlaney);  // densities up to 2
  const std::array<int, 3> dims{17, 20, 13};
  const auto h = half_sizes(dims);
  const Volume vol = voxelise_phantom(ph, dims);
  REQUIRE(vol.dims == dims);
  REQUIRE(vol.data.size() == 17u * 20u * 13u);
  const auto& w = kPhantomSmoothingWeights;
  double worst = 0.0, peak = 0.0;
  for (int k = 0; k < dims[2]; ++k)
    for (int j = 0; j < dims[1]; ++j)
      for (int i = 0; i < dims[0]; ++i) {
        double s = 0.0;
        for (int c = -3; c <= 3; ++c)
          for (int bb = -3; bb <= 3; ++bb)
            for (int a = -3; a <= 3; ++a) {
              const double x = i - dims[0] / 2 + 0.5 * a, y = j - dims[1] / 2 + 0.5 * bb,
                           z = k - dims[2] / 2 + 0.5 * c;
              s += w[a + 3] * w[bb + 3] * w[c + 3] *
                   phantom_density(ph, x / h[0], y / h[1], z / h[2]);
            }
        worst = std::max(worst, std::abs(s - vol.at(i, j, k)));
        peak = std::max(peak, std::abs(s));
      }
  // Mass bookkeeping: sum(V) = sum over the fine grid (x = (m - 3)/2 - N/2,
  // m = 0..2N+4 per axis) of cov_x cov_y cov_z f, with cov[m] the sum of the
  // weights of the voxels fine sample m feeds: 1/2 inside (each parity of the
  // 7 taps sums to 1/2), less within 2 voxels of the grid's faces, where the
  // kernel would need voxels outside the grid. On this small grid the head
  // reaches those faces (e.g. z: 0.9 * 6.5 = 5.85 voxels vs the last centre
  // at 6), so this checks the truncation as well. Tolerance: float storage of
  // ~4400 voxels, 1e-6 relative.
  std::array<std::vector<double>, 3> cov;
  for (int ax = 0; ax < 3; ++ax) {
    cov[ax].assign(2 * dims[ax] + 5, 0.0);
    for (int i = 0; i < dims[ax]; ++i)
      for (int a = -3; a <= 3; ++a) cov[ax][2 * i + 3 + a] += w[a + 3];
  }
  CHECK(cov[0][2 * 8 + 3] == Approx(0.5).epsilon(1e-15));
  CHECK(cov[0][3] == Approx(40.0 / 96).epsilon(1e-15));
  double fine_sum = 0.0, plain_fine_sum = 0.0, vox_sum = 0.0;
  for (int mz = 0; mz < 2 * dims[2] + 5; ++mz)
    for (int my = 0; my < 2 * dims[1] + 5; ++my)
      for (int mx = 0; mx < 2 * dims[0] + 5; ++mx) {
        const double f = phantom_density(ph, (0.5 * (mx - 3) - dims[0] / 2) / h[0],
                                         (0.5 * (my - 3) - dims[1] / 2) / h[1],
                                         (0.5 * (mz - 3) - dims[2] / 2) / h[2]);
        fine_sum += cov[0][mx] * cov[1][my] * cov[2][mz] * f;
        plain_fine_sum += f / 8;
      }
  for (float x : vol.data) vox_sum += x;
  std::printf("voxel sum %.6f, fine-grid sum with coverage %.6f, without (1/8 sum f) %.6f\n",
              vox_sum, fine_sum, plain_fine_sum);
  CHECK(vox_sum == Approx(fine_sum).epsilon(1e-6));
  std::printf("voxeliser vs brute force 17x20x13: max err %.2e (peak %.3f)\n", worst, peak);
  CHECK(peak > 1.0);  // the brain (1.02) and the skull were sampled
  CHECK(worst < 1e-6);
  // Thread count must not change the result (slabs recompute shared planes).
  const Volume one = voxelise_phantom(ph, dims, 1);
  const Volume three = voxelise_phantom(ph, dims, 3);
  CHECK(one.data == three.data);
}

TEST_CASE("voxelised phantom: mass and axis ray sums against the references", "[phantom]") {
  // Mass: sum(V) = (1/8) sum_fine f (the exact bookkeeping is checked by the
  // brute-force test above), the midpoint rule of the phantom's integral at
  // half-voxel step: a 3-D lattice count whose error decays like R^-1.5 per
  // ellipsoid (R in fine steps), judged against sum |rho| V as in the
  // projection mass test. Measured 1.9e-4 (64^3) and 3.3e-4 (48x64x40),
  // 3.4e-6 at 128^3. Tolerance 1e-3.
  //
  // Ray sums: the plain sum of voxels along an axis is, per ray, the
  // rectangle rule at half-voxel step of the field smoothed across the ray
  // (the parity sums of the weights along the ray are 1/2 each). Against the
  // exact projection of the smoothed field (project_smoothed_phantom) what
  // remains is that rule's error at the jumps the ray crosses along its own
  // axis: per jump up to +-(h/2) |jump|, h = 0.5 voxel, zero mean; for the
  // four skull crossings (jumps 1.0 and 0.8) rms ~ h/sqrt(12) sqrt(3.3) ~ 0.26
  // per ray at most. This is the aliasing floor of the voxel data itself (f_s
  // is not band-limited), the best any renderer of the volume can reach.
  // Measured NRMSE (rms diff / peak) 2.0e-3..7.2e-3, max |diff| 0.34..0.70 on
  // peaks 9..18 (64^3, 48x64x40); tolerance 1.2e-2. The unsmoothed analytic
  // projection differs in addition by the B-spline blur of every edge (skull
  // rim): measured NRMSE 3.7e-2..4.4e-2, max |diff| up to 6; it must be at
  // least 4x worse than the smoothed reference, which is why that exists.
  const auto ph = head_phantom();
  for (const std::array<int, 3> dims : {std::array<int, 3>{64, 64, 64}, {48, 64, 40}}) {
    const Volume vol = voxelise_phantom(ph, dims);
    double vsum = 0.0;
    for (float x : vol.data) vsum += x;
    const double mass = total_mass(ph, dims);
    const double e_mass = (vsum - mass) / total_abs_mass(ph, dims);
    std::printf("voxel mass dims %dx%dx%d: err / sum|rho|V %.2e (net relative %.2e)\n", dims[0],
                dims[1], dims[2], e_mass, vsum / mass - 1.0);
    CHECK(std::abs(e_mass) < 1e-3);

    const int size = 64;
    for (int axis = 0; axis < 3; ++axis) {
      const Vec3 d{axis == 0 ? 1.0 : 0.0, axis == 1 ? 1.0 : 0.0, axis == 2 ? 1.0 : 0.0};
      const ViewBasis b = make_view_basis(d);
      const Image sums = voxel_ray_sum(vol, b, axis, size);
      const Image smooth = project_smoothed_phantom(ph, dims, b, size, 1.0);
      const Image exact = project_phantom(ph, dims, b, size, 1.0);
      const double e_smooth = nrmse(sums, smooth), e_exact = nrmse(sums, exact);
      std::printf("ray sums dims %dx%dx%d axis %d (peak %.1f): NRMSE vs smoothed %.2e (max "
                  "%.3f), vs unsmoothed %.2e (max %.3f)\n",
                  dims[0], dims[1], dims[2], axis,
                  *std::max_element(smooth.pixels.begin(), smooth.pixels.end()), e_smooth,
                  max_abs_diff(sums, smooth), e_exact, max_abs_diff(sums, exact));
      CHECK(e_smooth < 1.2e-2);
      CHECK(e_exact > 4.0 * e_smooth);
    }
  }
}

TEST_CASE("smoothed projection equals the weighted sum of shifted projections", "[phantom]") {
  // P f_s(q) = sum_t w(t) P f(q + t): moving the query point by +t is moving
  // the phantom by -t (centres by -t_i / h_i in phantom units). The 343
  // shifted projections, summed without any merging of offsets, must match
  // project_smoothed_phantom (which merges coincident image-plane shifts) to
  // float rounding: tolerance 1e-5 absolute on values <= ~40.
  const auto ph = head_phantom();
  const std::array<int, 3> dims{40, 48, 36};
  const auto h = half_sizes(dims);
  const auto& w = kPhantomSmoothingWeights;
  for (const Vec3 d : {Vec3{0, 1, 0}, Vec3{1, -2, 0.7}}) {
    const ViewBasis b = make_view_basis(d);
    const int size = 40;
    std::vector<double> ref(size * size, 0.0);
    for (int c = -3; c <= 3; ++c)
      for (int bb = -3; bb <= 3; ++bb)
        for (int a = -3; a <= 3; ++a) {
          std::vector<Ellipsoid> moved = ph;
          for (Ellipsoid& e : moved) {
            e.x0 -= 0.5 * a / h[0];
            e.y0 -= 0.5 * bb / h[1];
            e.z0 -= 0.5 * c / h[2];
          }
          const Image img = project_phantom(moved, dims, b, size, 1.1);
          const double wt = w[a + 3] * w[bb + 3] * w[c + 3];
          for (size_t n = 0; n < ref.size(); ++n) ref[n] += wt * img.pixels[n];
        }
    const Image smooth = project_smoothed_phantom(ph, dims, b, size, 1.1);
    double worst = 0.0, peak = 0.0;
    for (size_t n = 0; n < ref.size(); ++n) {
      worst = std::max(worst, std::abs(ref[n] - smooth.pixels[n]));
      peak = std::max(peak, std::abs(ref[n]));
    }
    std::printf("smoothed vs 343 shifted projections d (%g,%g,%g): max err %.2e (peak %.2f)\n",
                d.x, d.y, d.z, worst, peak);
    CHECK(peak > 5.0);
    CHECK(worst < 1e-5);
  }
}

TEST_CASE("phantom functions reject invalid input", "[phantom]") {
  const auto ph = head_phantom();
  const ViewBasis b = make_view_basis({0, 0, 1});
  CHECK_THROWS_AS(voxelise_phantom({0, 8, 8}), Error);
  CHECK_THROWS_AS(voxelise_phantom({8, -1, 8}), Error);
  CHECK_THROWS_AS(voxelise_phantom({8, 8, 100000}), Error);
  CHECK_THROWS_AS(voxelise_phantom({4096, 4096, 4096}), Error);  // 2^36 voxels, before allocating
  CHECK_THROWS_AS(project_phantom(ph, {8, 8, 8}, b, 0, 1.0), Error);
  CHECK_THROWS_AS(project_phantom(ph, {8, 8, 8}, b, 8, 0.0), Error);
  CHECK_THROWS_AS(project_phantom(ph, {8, 8, 8}, b, 8, std::nan("")), Error);
  CHECK_THROWS_AS(project_phantom(ph, {8, 8, 8}, b, 8, 1.0, 0), Error);
  CHECK_THROWS_AS(project_phantom(ph, {0, 8, 8}, b, 8, 1.0), Error);
  CHECK_THROWS_AS(project_smoothed_phantom(ph, {8, 8, 8}, b, -3, 1.0), Error);
  ViewBasis bad = b;
  bad.d = {0, 0, 2};
  CHECK_THROWS_AS(project_phantom(ph, {8, 8, 8}, bad, 8, 1.0), Error);
  std::vector<Ellipsoid> flat{{0.5, 0.0, 0.5, 0, 0, 0, 0, 1.0}};
  CHECK_THROWS_AS(project_phantom(flat, {8, 8, 8}, b, 8, 1.0), Error);
  CHECK_THROWS_AS(voxelise_phantom(flat, {8, 8, 8}), Error);
  CHECK_NOTHROW(project_phantom(ph, {8, 8, 8}, b, 8, 1.0));
}
