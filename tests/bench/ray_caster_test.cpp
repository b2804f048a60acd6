#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "bench/baselines/ray_caster.h"
#include "common/error.h"
#include "common/geometry.h"
#include "render/image_metrics.h"
#include "common/image_synthesis.h"
#include "server/phantom.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

using namespace fwvr;

using fwvr::testing::random_volume;

namespace {


// World point of pixel (c, r) under the geometry convention.
Vec3 pixel_point(const ViewBasis& b, int size, double pixel, int c, int r) {
  return ((c - size / 2) * pixel) * b.u + ((r - size / 2) * pixel) * b.v;
}

// The trilinear interpolant of the zero-extended volume at continuous index
// g, in double (independent of the ray caster's code).
double trilinear_double(const Volume& vol, double gx, double gy, double gz) {
  const double g[3] = {gx, gy, gz};
  int i0[3];
  double f[3];
  for (int a = 0; a < 3; ++a) {
    const double fl = std::floor(g[a]);
    i0[a] = static_cast<int>(fl);
    f[a] = g[a] - fl;
  }
  double sum = 0;
  for (int c = 0; c < 8; ++c) {
    int idx[3];
    double w = 1;
    bool inside = true;
    for (int a = 0; a < 3; ++a) {
      const int bit = (c >> a) & 1;
      idx[a] = i0[a] + bit;
      w *= bit ? f[a] : 1 - f[a];
      inside &= idx[a] >= 0 && idx[a] < vol.dims[a];
    }
    if (inside) sum += w * vol.at(idx[0], idx[1], idx[2]);
  }
  return sum;
}

// Brute-force line integral of the trilinear interpolant through world point
// q along d: the midpoint rule with world step h
// over [-t_max, t_max] (the whole support), in double, no clipping.
double brute_force_ray(const Volume& vol, Vec3 q, Vec3 d, double t_max, double h) {
  const long long n = static_cast<long long>(std::ceil(2 * t_max / h));
  double sum = 0;
  for (long long k = 0; k < n; ++k) {
    const Vec3 x = q + (-t_max + (k + 0.5) * h) * d;
    sum += trilinear_double(vol, x.x / vol.spacing[0] + vol.dims[0] / 2, x.y / vol.spacing[1] + vol.dims[1] / 2,
                            x.z / vol.spacing[2] + vol.dims[2] / 2);
  }
  return sum * h;
}

double max_abs_pixel(const Image& a) {
  double m = 0;
  for (float x : a.pixels) m = std::max(m, double(std::abs(x)));
  return m;
}

Image render_fvr(const Volume& vol, const ViewBasis& basis, int size, double pixel, double pad,
                 const std::string& kernel) {
  SpectrumOptions o;
  o.pad = pad;
  o.kernel = parse_kernel(kernel);
  const Spectrum sp = Spectrum::build(vol, o);
  const HalfSpectrum a0 = extract_slice(sp, SliceRequest{basis, size, pixel, o.kernel});
  ImageSynthesiser synth(size);
  return synth.synthesise(a0);
}

}  // namespace

TEST_CASE("axis-aligned views through voxel centres equal the voxel sum x spacing", "[raycast]") {
  // Spacing (0.5, 1, 0.25) and pixel 1: every image axis is hit at voxel
  // centres (s / s_a is an integer), and h = 0.5 x 0.25 world is 1/4, 1/8,
  // 1/2 voxel along x, y, z: the lattice t_k = (k + 1/2) h starts on the
  // voxel at N_a/2 and divides every voxel, so the midpoint rule integrates
  // the piecewise-linear trilinear field exactly (and, the count per voxel
  // being even, no nearest-cell face falls on a sample). Odd and even dims.
  const Volume vol = random_volume({9, 12, 10}, {0.5, 1.0, 0.25}, 7);
  const int M = 16;
  const double pixel = 1.0;
  const std::vector<Vec3> dirs = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  for (RaySampling sampling : {RaySampling::kTrilinear, RaySampling::kNearest}) {
    for (const Vec3& dir : dirs) {
      const ViewBasis b = make_view_basis(dir);
      RayCastOptions opt;
      opt.sampling = sampling;
      const Image img = ray_cast(vol, b, M, pixel, opt);
      int axis = 0;
      for (int a = 0; a < 3; ++a)
        if (std::abs(b.d[a]) > 0.5) axis = a;
      int nonzero = 0;
      for (int r = 0; r < M; ++r)
        for (int c = 0; c < M; ++c) {
          const Vec3 q = pixel_point(b, M, pixel, c, r);
          std::array<int, 3> idx{};
          bool inside = true;
          for (int a = 0; a < 3; ++a) {
            if (a == axis) continue;
            const double g = q[a] / vol.spacing[a] + vol.dims[a] / 2;
            REQUIRE(g == std::round(g));  // the ray goes through voxel centres
            idx[a] = static_cast<int>(g);
            inside &= idx[a] >= 0 && idx[a] < vol.dims[a];
          }
          double sum = 0, sum_abs = 0;
          if (inside)
            for (idx[axis] = 0; idx[axis] < vol.dims[axis]; ++idx[axis]) {
              const double x = vol.at(idx[0], idx[1], idx[2]);
              sum += x;
              sum_abs += std::abs(x);
            }
          const double expected = sum * vol.spacing[axis];
          nonzero += expected != 0;
          // Float rounding only: every sample is one float lerp chain with
          // weights exactly 0 or 1 off-axis (a + f (b - a) with f = 1 is b to
          // 1 ulp), summed in double over <= 80 samples: 1e-6 relative per
          // sample, bounded by 1e-5 of sum |V| x spacing.
          INFO("direction " << dir.x << "," << dir.y << "," << dir.z << " pixel " << c << "," << r);
          REQUIRE(std::abs(img.at(c, r) - expected) <= 1e-5 * sum_abs * vol.spacing[axis] + 1e-7);
        }
      REQUIRE(nonzero >= 15);  // the volume is in the picture (15 to 60 pixels per view)
    }
  }
}

TEST_CASE("oblique rays through a random volume against brute-force integration", "[raycast]") {
  // Random voxels (the roughest field: every cell a different cubic along the
  // ray), anisotropic spacing, odd and even dims, an oblique direction and a
  // pixel that is no divisor of the spacing.
  const Volume vol = random_volume({13, 16, 11}, {1.0, 0.8, 1.3}, 11);
  const ViewBasis b = make_view_basis({0.37, -0.61, 0.7});
  const int M = 28;
  const double pixel = 0.9;
  // Brute force over the whole support: the box half-diagonal plus 2 voxels;
  // 1e-3 voxel steps put its own midpoint error below 1e-7 of a pixel.
  const double t_max = 0.5 * std::sqrt(std::pow(14 * 1.0, 2) + std::pow(17 * 0.8, 2) + std::pow(12 * 1.3, 2)) + 3;
  Image ref(M, M);
  for (int r = 0; r < M; ++r)
    for (int c = 0; c < M; ++c)
      ref.at(c, r) = static_cast<float>(brute_force_ray(vol, pixel_point(b, M, pixel, c, r), b.d, t_max, 8e-4));
  const double peak = max_abs_pixel(ref);
  REQUIRE(peak > 5);

  auto max_err = [&](double step) {
    RayCastOptions o;
    o.step = step;
    return max_abs_error(ray_cast(vol, b, M, pixel, o), ref) / peak;
  };
  const double e_fine = max_err(1.0 / 64);
  const double e_half = max_err(0.5);
  const double e_quarter = max_err(0.25);
  std::printf("ray_caster oblique random: max error / peak  step 1/64 %.3g  1/4 %.3g  1/2 %.3g\n", e_fine, e_quarter,
              e_half);
  // Step 1/64: midpoint error ~ h^2/24 |f''| per unit length with |f''| ~ a
  // few x max|V| / voxel^2 on random data (h^2 ~ 2.4e-4), plus float
  // rounding (1e-7 per sample): measured 2.6e-6; bound 2e-5.
  CHECK(e_fine < 2e-5);
  // Step 1/2 (the default): measured 2.6e-3 of the peak; bound 6e-3.
  CHECK(e_half < 6e-3);
  // Second order: halving the step divides the error by ~4 (measured 3.8;
  // the kinks at the cell faces, met at random offsets from the lattice,
  // make it irregular).
  CHECK(e_half / e_quarter > 2.5);
  CHECK(e_half / e_quarter < 6.5);

  // Threads split rows only: the image is bit for bit the same.
  RayCastOptions one, two;
  one.threads = 1;
  two.threads = 2;
  REQUIRE(ray_cast(vol, b, M, pixel, one).pixels == ray_cast(vol, b, M, pixel, two).pixels);
}

TEST_CASE("voxelised phantom at 128^3: ray casting, the smoothed projection and FVR", "[raycast][phantom]") {
  const int n = 128;
  const std::array<int, 3> dims{n, n, n};
  const Volume vol = voxelise_phantom(dims);
  const auto ellipsoids = head_phantom();
  const ViewBasis b = make_view_basis({1, 0.7, 0.4});
  const Image smooth = project_smoothed_phantom(ellipsoids, dims, b, n, 1.0);
  const Image exact = project_phantom(ellipsoids, dims, b, n, 1.0);

  const Image rc = ray_cast(vol, b, n, 1.0);
  RayCastOptions fine;
  fine.step = 0.125;
  const Image rc_fine = ray_cast(vol, b, n, 1.0, fine);
  RayCastOptions near;
  near.sampling = RaySampling::kNearest;
  const Image rc_near = ray_cast(vol, b, n, 1.0, near);
  const Image fvr = render_fvr(vol, b, n, 1.0, 0.2, "cubic");       // the paper's setting
  const Image fvr_kb = render_fvr(vol, b, n, 1.0, 1.0, "kb6");      // near-exact FVR

  const double e_rc = nrmse(rc, smooth), e_rc_fine = nrmse(rc_fine, smooth), e_near = nrmse(rc_near, smooth);
  const double e_fvr = nrmse(fvr, smooth), e_kb = nrmse(fvr_kb, smooth);
  const double rc_vs_fvr = nrmse(rc, fvr, {}), rc_vs_kb = nrmse(rc, fvr_kb);
  std::printf(
      "ray_caster phantom 128: NRMSE vs smoothed  rc %.3g  rc(step 1/8) %.3g  nearest %.3g  fvr cubic/0.2 %.3g  "
      "fvr kb6/1.0 %.3g | vs analytic  rc %.3g  fvr %.3g | rc vs fvr %.3g  rc vs kb6 %.3g\n",
      e_rc, e_rc_fine, e_near, e_fvr, e_kb, nrmse(rc, exact), nrmse(fvr, exact), rc_vs_fvr, rc_vs_kb);

  // Ray casting against the exact projection of the field the voxels sample:
  // what remains is trilinear interpolation of f_s between voxel centres (its
  // edges are ~2 voxels wide) and the step. Trilinear interpolation is a blur
  // in projection (tent weights, variance 1/6 voxel^2 per axis, against 1/12
  // for the nearest voxel's box), which dominates: measured 6.9e-3 at step
  // 1/2 and at step 1/8 alike; bound 1e-2.
  const double kRayCastError = 1e-2;
  CHECK(e_rc < kRayCastError);
  CHECK(std::abs(e_rc_fine - e_rc) < 0.1 * e_rc);  // the step is not what limits it
  // Nearest-voxel sampling: less blur, more staircase; measured 6.3e-3 (the
  // RMS does not rank it below trilinear in projection); bound 1e-2.
  CHECK(e_near < 1e-2);
  // FVR, cubic at 20 % padding (the paper's setting): dishing and aliasing of
  // the frequency-domain interpolation. Measured 4.0e-2; bound 5e-2.
  const double kFvrCubicError = 5e-2;
  CHECK(e_fvr < kFvrCubicError);
  // Both methods render the same volume: they agree within the sum of their
  // documented errors (the triangle inequality of the RMS). Measured 3.8e-2.
  CHECK(rc_vs_fvr < kRayCastError + kFvrCubicError);
  // With an accurate Fourier kernel (KB6, premultiplied, 100 % padding) FVR is
  // better than the ray caster (measured 2.5e-3), so rc vs kb6 is the ray
  // caster's own error (measured 6.6e-3).
  CHECK(e_kb < 0.5 * e_rc);
  CHECK(std::abs(rc_vs_kb - e_rc) < 0.5 * e_rc);
}

TEST_CASE("ray_cast refuses bad input", "[raycast][invalid]") {
  const Volume vol = random_volume({8, 8, 8}, {1, 1, 1}, 3);
  const ViewBasis b = make_view_basis({1, 1, 0});
  REQUIRE_NOTHROW(ray_cast(vol, b, 8, 1.0));
  CHECK_THROWS_AS(ray_cast(vol, b, 8, 0.0), Error);
  CHECK_THROWS_AS(ray_cast(vol, b, 8, -1.0), Error);
  CHECK_THROWS_AS(ray_cast(vol, b, 8, std::numeric_limits<double>::quiet_NaN()), Error);
  CHECK_THROWS_AS(ray_cast(vol, b, 0, 1.0), Error);
  CHECK_THROWS_AS(ray_cast(vol, b, 20000, 1.0), Error);

  Volume empty;
  CHECK_THROWS_AS(ray_cast(empty, b, 8, 1.0), Error);
  Volume short_data = vol;
  short_data.data.pop_back();
  CHECK_THROWS_AS(ray_cast(short_data, b, 8, 1.0), Error);
  Volume flat = vol;
  flat.spacing[1] = 0;
  CHECK_THROWS_AS(ray_cast(flat, b, 8, 1.0), Error);

  RayCastOptions o;
  o.step = 0;
  CHECK_THROWS_AS(ray_cast(vol, b, 8, 1.0, o), Error);
  o.step = 0.75;
  CHECK_THROWS_AS(ray_cast(vol, b, 8, 1.0, o), Error);

  ViewBasis skew = b;
  skew.u = {1, 0, 0};  // not perpendicular to d = (1, 1, 0) / sqrt 2
  CHECK_THROWS_AS(ray_cast(vol, skew, 8, 1.0), Error);
  ViewBasis longer = b;
  longer.d = 2.0 * b.d;
  CHECK_THROWS_AS(ray_cast(vol, longer, 8, 1.0), Error);
}
