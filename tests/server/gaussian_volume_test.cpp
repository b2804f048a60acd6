// The Gaussian test volumes (server/gaussian_volume.h) against brute force:
// the exact projection against the voxel sum along a grid axis (a Riemann
// sum of a band-limited function is its integral to rounding), and against a
// numerical line integral of the continuous blobs along an oblique ray.

#include <catch2/catch.hpp>

#include <cmath>

#include "server/gaussian_volume.h"
#include "tests/support/test_support.h"

using namespace fwvr;
using Catch::Matchers::Contains;

namespace {

double blob_value(const std::vector<GaussianBlob>& blobs, Vec3 p) {
  double sum = 0;
  for (const auto& g : blobs) {
    const auto& s = g.covariance;
    // Solve S y = x by Cramer's rule (3 x 3, well conditioned here).
    const double x[3] = {p.x - g.centre.x, p.y - g.centre.y, p.z - g.centre.z};
    auto det = [](const double m[9]) {
      return m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) +
             m[2] * (m[3] * m[7] - m[4] * m[6]);
    };
    double m[9];
    for (int i = 0; i < 9; ++i) m[i] = s[i];
    const double d = det(m);
    double q = 0;
    for (int c = 0; c < 3; ++c) {
      double mc[9];
      for (int i = 0; i < 9; ++i) mc[i] = s[i];
      for (int r = 0; r < 3; ++r) mc[3 * r + c] = x[r];
      q += x[c] * det(mc) / d;
    }
    sum += g.amplitude * std::exp(-0.5 * q);
  }
  return sum;
}

}  // namespace

TEST_CASE("Gaussian projection equals the voxel sum along a grid axis", "[gaussian_volume]") {
  const std::array<int, 3> dims{40, 36, 44};
  const std::array<double, 3> spacing{1.0, 1.0, 1.0};
  const auto blobs = random_gaussian_blobs(dims, spacing, 3, 7);
  const Volume v = voxelise_gaussians(blobs, dims, spacing);
  // d = +z, up = +y: u = d x up = (-1, 0, 0)... as make_view_basis builds it;
  // pixel (c, r) lies on voxel columns when s = 1 and M = 44.
  const ViewBasis b = make_view_basis({0, 0, 1}, {0, 1, 0});
  const int m = 44;
  const Image img = project_gaussians(blobs, b, m, 1.0);
  double worst = 0, peak = 0;
  for (int r = 0; r < m; ++r)
    for (int c = 0; c < m; ++c) {
      const Vec3 p = double(c - m / 2) * b.u + double(r - m / 2) * b.v;
      const int i = static_cast<int>(std::lround(p.x)) + dims[0] / 2, j = static_cast<int>(std::lround(p.y)) + dims[1] / 2;
      double sum = 0;
      if (i >= 0 && i < dims[0] && j >= 0 && j < dims[1])
        for (int k = 0; k < dims[2]; ++k) sum += v.at(i, j, k);
      worst = std::max(worst, std::abs(sum - img.at(c, r)));
      peak = std::max(peak, double(img.at(c, r)));
    }
  REQUIRE(peak > 1);
  // float voxels summed in double: ~1e-7 of the peak.
  CHECK(worst / peak < 1e-6);
}

TEST_CASE("Gaussian projection equals a numerical line integral along an oblique ray", "[gaussian_volume]") {
  const std::array<int, 3> dims{50, 42, 38};
  const std::array<double, 3> spacing{1.0, 1.3, 1.4};
  const auto blobs = random_gaussian_blobs(dims, spacing, 4, 99);
  const ViewBasis b = make_view_basis({0.3, -0.8, 0.5});
  const int m = 32;
  const double s = 1.5;
  const Image img = project_gaussians(blobs, b, m, s);
  for (int r = 4; r < m; r += 7)
    for (int c = 3; c < m; c += 5) {
      const Vec3 p = double(c - m / 2) * s * b.u + double(r - m / 2) * s * b.v;
      // Composite Simpson over t in [-80, 80], step 0.05 (blob sd >= 3).
      const int n = 3200;
      const double h = 160.0 / n;
      double sum = 0;
      for (int k = 0; k <= n; ++k) {
        const double w = (k == 0 || k == n) ? 1 : (k % 2 ? 4 : 2);
        sum += w * blob_value(blobs, p + (-80 + k * h) * b.d);
      }
      sum *= h / 3;
      CHECK(img.at(c, r) == Approx(sum).epsilon(1e-5).margin(1e-6));
    }
}

TEST_CASE("Gaussian blobs stay band-limited and inside the grid, or are refused", "[gaussian_volume]") {
  const std::array<double, 3> spacing{1.0, 1.2, 1.4};
  const auto blobs = random_gaussian_blobs({64, 56, 48}, spacing, 6, 3);
  REQUIRE(blobs.size() == 6);
  for (const auto& g : blobs) {
    // Smallest variance along any axis >= (2.2 * 1.4)^2 needs the smallest eigenvalue;
    // the diagonal is a weaker check that can still fail.
    for (int i = 0; i < 3; ++i) CHECK(g.covariance[4 * i] >= (2.2 * 1.4) * (2.2 * 1.4) * 0.999);
  }
  CHECK_THAT(fwvr::testing::error_of([&] { random_gaussian_blobs({12, 12, 12}, spacing, 1, 1); }),
             Contains("too small"));
  CHECK_THAT(fwvr::testing::error_of([&] { random_gaussian_blobs({64, 64, 64}, spacing, 0, 1); }), Contains("count"));
}
