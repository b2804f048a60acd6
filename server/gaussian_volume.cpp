#include "server/gaussian_volume.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>

#include "common/error.h"
#include "common/parallel.h"

namespace fwvr {
namespace {

constexpr double kMinSdPerSpacing = 2.2;  // band limit (header)
constexpr double kMarginSd = 6.5;         // truncation (header)

using Mat3 = std::array<double, 9>;

Mat3 multiply(const Mat3& a, const Mat3& b) {
  Mat3 c{};
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 3; ++j) c[3 * r + j] += a[3 * r + k] * b[3 * k + j];
  return c;
}

double det3(const Mat3& m) {
  return m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) +
         m[2] * (m[3] * m[7] - m[4] * m[6]);
}

Mat3 inverse3(const Mat3& m) {
  const double d = det3(m);
  require(d > 0, "gaussian blob: covariance is not positive definite");
  return {(m[4] * m[8] - m[5] * m[7]) / d, (m[2] * m[7] - m[1] * m[8]) / d, (m[1] * m[5] - m[2] * m[4]) / d,
          (m[5] * m[6] - m[3] * m[8]) / d, (m[0] * m[8] - m[2] * m[6]) / d, (m[2] * m[3] - m[0] * m[5]) / d,
          (m[3] * m[7] - m[4] * m[6]) / d, (m[1] * m[6] - m[0] * m[7]) / d, (m[0] * m[4] - m[1] * m[3]) / d};
}

// Rotation from a random unit quaternion.
Mat3 random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  double q[4];
  double len = 0;
  for (double& x : q) {
    x = n(rng);
    len += x * x;
  }
  len = std::sqrt(len);
  for (double& x : q) x /= len;
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
          2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}

}  // namespace

std::vector<GaussianBlob> random_gaussian_blobs(const std::array<int, 3>& dims, const std::array<double, 3>& spacing,
                                                int count, uint32_t seed) {
  require(count >= 1, "gaussian blobs: count must be >= 1");
  const double sd_min = kMinSdPerSpacing * std::max({spacing[0], spacing[1], spacing[2]});
  // Half extent of the grid on the short side of the centre: voxel i sits at
  // (i - N/2) s, so the grid spans [-(N/2) s, (N - 1 - N/2) s].
  double half = 1e300;
  for (int i = 0; i < 3; ++i) half = std::min(half, (dims[i] - 1 - dims[i] / 2) * spacing[i]);
  const double sd_max = std::min(2 * sd_min, 0.9 * half / kMarginSd);
  require(sd_max >= sd_min, "gaussian blobs: the grid is too small for band-limited blobs (" +
                                std::to_string(half) + " world units from the centre)");
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uni(0, 1);
  std::vector<GaussianBlob> blobs;
  for (int b = 0; b < count; ++b) {
    GaussianBlob g;
    double sd[3];
    for (double& s : sd) s = sd_min + (sd_max - sd_min) * uni(rng);
    const Mat3 r = random_rotation(rng);
    Mat3 d{sd[0] * sd[0], 0, 0, 0, sd[1] * sd[1], 0, 0, 0, sd[2] * sd[2]};
    Mat3 rt{r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]};
    g.covariance = multiply(multiply(r, d), rt);
    // Room left for the centre: the largest sd is at most sd_max on any axis.
    const double room = half - kMarginSd * std::max({sd[0], sd[1], sd[2]});
    g.centre = {(2 * uni(rng) - 1) * room, (2 * uni(rng) - 1) * room, (2 * uni(rng) - 1) * room};
    g.amplitude = 0.5 + uni(rng);
    blobs.push_back(g);
  }
  return blobs;
}

Volume voxelise_gaussians(const std::vector<GaussianBlob>& blobs, const std::array<int, 3>& dims,
                          const std::array<double, 3>& spacing) {
  Volume v;
  v.dims = dims;
  v.spacing = spacing;
  v.name = "gaussians";
  v.data.assign(v.voxel_count(), 0.f);
  std::vector<Mat3> inv;
  for (const auto& g : blobs) inv.push_back(inverse3(g.covariance));
  parallel_for(0, dims[2], [&](int lo, int hi) {
    for (int k = lo; k < hi; ++k)
      for (int j = 0; j < dims[1]; ++j)
        for (int i = 0; i < dims[0]; ++i) {
          const double p[3] = {(i - dims[0] / 2) * spacing[0], (j - dims[1] / 2) * spacing[1],
                               (k - dims[2] / 2) * spacing[2]};
          double sum = 0;
          for (size_t b = 0; b < blobs.size(); ++b) {
            const double x[3] = {p[0] - blobs[b].centre.x, p[1] - blobs[b].centre.y, p[2] - blobs[b].centre.z};
            const Mat3& q = inv[b];
            double e = 0;
            for (int r = 0; r < 3; ++r) e += x[r] * (q[3 * r] * x[0] + q[3 * r + 1] * x[1] + q[3 * r + 2] * x[2]);
            sum += blobs[b].amplitude * std::exp(-0.5 * e);
          }
          v.at(i, j, k) = static_cast<float>(sum);
        }
  });
  return v;
}

Image project_gaussians(const std::vector<GaussianBlob>& blobs, const ViewBasis& basis, int size, double pixel) {
  require(size > 0 && pixel > 0, "gaussian projection: size and pixel must be positive");
  struct Projected {
    double cu, cv, a, b, c, scale;  // centre, S2^-1 = [[a, b], [b, c]], peak
  };
  std::vector<Projected> pr;
  const Vec3 u = basis.u, w = basis.v;
  for (const auto& g : blobs) {
    const Mat3& s = g.covariance;
    auto form = [&](Vec3 x, Vec3 y) {
      double t = 0;
      for (int r = 0; r < 3; ++r) t += x[r] * (s[3 * r] * y[0] + s[3 * r + 1] * y[1] + s[3 * r + 2] * y[2]);
      return t;
    };
    const double s11 = form(u, u), s12 = form(u, w), s22 = form(w, w);
    const double d2 = s11 * s22 - s12 * s12;
    Projected p;
    p.cu = dot(u, g.centre);
    p.cv = dot(w, g.centre);
    p.a = s22 / d2;
    p.b = -s12 / d2;
    p.c = s11 / d2;
    p.scale = g.amplitude * std::sqrt(2 * std::numbers::pi) * std::sqrt(det3(s) / d2);
    pr.push_back(p);
  }
  Image img(size, size);
  parallel_for(0, size, [&](int lo, int hi) {
    for (int r = lo; r < hi; ++r)
      for (int c = 0; c < size; ++c) {
        double sum = 0;
        for (const auto& p : pr) {
          const double x = (c - size / 2) * pixel - p.cu, y = (r - size / 2) * pixel - p.cv;
          sum += p.scale * std::exp(-0.5 * (p.a * x * x + 2 * p.b * x * y + p.c * y * y));
        }
        img.at(c, r) = static_cast<float>(sum);
      }
  });
  return img;
}

}  // namespace fwvr
