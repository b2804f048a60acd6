#include "server/phantom.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <numbers>
#include <string>
#include <utility>

#include "common/error.h"
#include "common/parallel.h"

namespace fwvr {
namespace {

constexpr int kMaxDim = 4096;
constexpr size_t kMaxVoxels = size_t{1} << 32;  // 16 GiB of floats

// An ellipsoid with its rotation and inverse squared semi-axes precomputed.
// inside() is THE membership test of this file: phantom_density and the
// voxeliser both call it, so they agree bit for bit.
struct PreparedEllipsoid {
  double x0, y0, z0;
  double cs, sn;          // cos phi, sin phi
  double ia2, ib2, ic2;   // 1/a^2, 1/b^2, 1/c^2
  double a, b, c;
  double density;

  explicit PreparedEllipsoid(const Ellipsoid& e)
      : x0(e.x0), y0(e.y0), z0(e.z0),
        cs(std::cos(e.phi_deg * std::numbers::pi / 180.0)),
        sn(std::sin(e.phi_deg * std::numbers::pi / 180.0)),
        ia2(1.0 / (e.a * e.a)), ib2(1.0 / (e.b * e.b)), ic2(1.0 / (e.c * e.c)),
        a(e.a), b(e.b), c(e.c), density(e.density) {}

  // |S^-1 R(-phi)(p - p0)|^2 <= 1, R(-phi) (X, Y) = (cs X + sn Y, -sn X + cs Y).
  bool inside(double px, double py, double pz) const {
    const double X = px - x0, Y = py - y0, Z = pz - z0;
    const double qx = cs * X + sn * Y;
    const double qy = -sn * X + cs * Y;
    return qx * qx * ia2 + qy * qy * ib2 + Z * Z * ic2 <= 1.0;
  }
};

void check_ellipsoids(const std::vector<Ellipsoid>& ellipsoids) {
  for (size_t n = 0; n < ellipsoids.size(); ++n) {
    const Ellipsoid& e = ellipsoids[n];
    require(std::isfinite(e.a) && std::isfinite(e.b) && std::isfinite(e.c) && e.a > 0 &&
                e.b > 0 && e.c > 0,
            "phantom: ellipsoid " + std::to_string(n) + " needs finite semi-axes > 0");
    require(std::isfinite(e.x0) && std::isfinite(e.y0) && std::isfinite(e.z0) &&
                std::isfinite(e.phi_deg) && std::isfinite(e.density),
            "phantom: ellipsoid " + std::to_string(n) + " has a non-finite parameter");
  }
}

void check_dims(std::array<int, 3> dims) {
  for (int i = 0; i < 3; ++i)
    require(dims[i] >= 1 && dims[i] <= kMaxDim,
            "phantom: volume dimension " + std::to_string(i) + " is " + std::to_string(dims[i]) +
                ", expected 1.." + std::to_string(kMaxDim));
}

void check_voxel_count(std::array<int, 3> dims) {
  const size_t n = static_cast<size_t>(dims[0]) * dims[1] * dims[2];
  require(n <= kMaxVoxels, "phantom: volume of " + std::to_string(n) + " voxels exceeds " +
                               std::to_string(kMaxVoxels));
}

std::vector<PreparedEllipsoid> prepare(const std::vector<Ellipsoid>& ellipsoids) {
  check_ellipsoids(ellipsoids);
  return {ellipsoids.begin(), ellipsoids.end()};
}

// h_i = N_i / 2.0: phantom coordinate p_i = x_i / h_i (see phantom.h).
std::array<double, 3> phantom_half_sizes(std::array<int, 3> dims) {
  return {dims[0] / 2.0, dims[1] / 2.0, dims[2] / 2.0};
}

// Phantom coordinate of fine sample m along an axis of size n: the fine
// samples sit at world x = (m - 3)/2 - n/2 (integer n/2), m = 0 .. 2n + 4, so
// fine sample 2 i + 3 is voxel i's centre and 2 i + 3 + a (a in -3..3) are
// its seven B-spline taps.
std::vector<double> fine_coordinates(int n) {
  std::vector<double> p(2 * static_cast<size_t>(n) + 5);
  const double h = n / 2.0;
  for (size_t m = 0; m < p.size(); ++m)
    p[m] = (0.5 * (static_cast<double>(m) - 3.0) - (n / 2)) / h;
  return p;
}

// ---------------------------------------------------------------- voxeliser

// Voxelises coarse planes k in [klo, khi). Fine planes mz in [2 klo, 2 khi + 4]
// are visited in order; each fine row (my, mz) is filled with the exact
// membership densities f at its 2 Nx + 5 fine samples (only inside the
// row's x-interval of each ellipsoid, widened by one sample, is the test
// evaluated), then filtered and decimated along x into G[my] (Nx values).
// Each coarse row j of the fine plane is H_j = sum_b w_b G[2j + 3 + b], and
// adds w_c H_j to coarse plane k for every c with 2k + 3 + c = mz.
void voxelise_slab(const std::vector<PreparedEllipsoid>& ells, std::array<int, 3> dims,
                   int klo, int khi, float* out) {
  const int nx = dims[0], ny = dims[1], nz = dims[2];
  const int fx = 2 * nx + 5, fy = 2 * ny + 5;
  const std::array<double, 3> h = phantom_half_sizes(dims);
  const std::vector<double> px = fine_coordinates(nx), py = fine_coordinates(ny),
                            pz = fine_coordinates(nz);
  const auto& w = kPhantomSmoothingWeights;

  // Per-ellipsoid x-interval coefficients of the quadratic A X^2 + B X + C <= 0
  // (X = px - x0) at fixed Y = py - y0 and rz = 1 - Z^2/c^2:
  //   A = cs^2/a^2 + sn^2/b^2, B = 2 Y cs sn (1/a^2 - 1/b^2),
  //   C = Y^2 (sn^2/a^2 + cs^2/b^2) - rz.
  // The cross-section is the ellipse |(qx/a, qy/b)| <= sqrt(rz); its y extent
  // is y0 +- sqrt(rz) ey with ey = sqrt(a^2 sn^2 + b^2 cs^2).
  struct RowCoefficients {
    double A, Bfac, Cfac, ey;
  };
  std::vector<RowCoefficients> rc;
  rc.reserve(ells.size());
  for (const auto& e : ells)
    rc.push_back({e.cs * e.cs * e.ia2 + e.sn * e.sn * e.ib2, 2.0 * e.cs * e.sn * (e.ia2 - e.ib2),
                  e.sn * e.sn * e.ia2 + e.cs * e.cs * e.ib2,
                  std::sqrt(e.a * e.a * e.sn * e.sn + e.b * e.b * e.cs * e.cs)});

  std::vector<double> row(fx, 0.0);                         // fine densities of one row
  std::vector<double> g(static_cast<size_t>(fy) * nx, 0.0);  // x-filtered fine rows
  std::vector<char> g_valid(fy, 0);
  std::vector<double> hrow(nx);
  std::vector<std::pair<int, double>> active;  // ellipsoids cutting the plane: index, rz
  active.reserve(ells.size());

  for (int mz = 2 * klo; mz <= 2 * (khi - 1) + 6; ++mz) {
    const double z = pz[mz];
    active.clear();
    for (size_t n = 0; n < ells.size(); ++n) {
      const double Z = z - ells[n].z0;
      const double rz = 1.0 - Z * Z * ells[n].ic2;
      if (rz >= 0.0) active.emplace_back(static_cast<int>(n), rz);
    }
    if (active.empty()) continue;

    // Fine rows of this plane, filtered along x.
    int my_lo = fy, my_hi = -1;  // range of valid G rows
    int ix_lo = nx, ix_hi = -1;  // union of the rows' non-zero x ranges
    std::fill(g_valid.begin(), g_valid.end(), 0);
    for (int my = 0; my < fy; ++my) {
      const double y = py[my];
      int m_min = fx, m_max = -1;  // touched fine samples
      for (const auto& [n, rz] : active) {
        const PreparedEllipsoid& e = ells[n];
        const RowCoefficients& q = rc[n];
        const double Y = y - e.y0;
        const double r = std::sqrt(rz);
        // Two fine steps (1/h in phantom units) of slack so that rounding
        // never drops a boundary row; inside() decides.
        if (std::abs(Y) > r * q.ey + 1.0 / h[1]) continue;
        const double B = q.Bfac * Y, C = q.Cfac * Y * Y - rz;
        const double disc = std::max(0.0, B * B - 4.0 * q.A * C);
        const double sq = std::sqrt(disc);
        const double xl = e.x0 + (-B - sq) / (2.0 * q.A);
        const double xr = e.x0 + (-B + sq) / (2.0 * q.A);
        // Fine index of phantom x: m = 3 + 2 (x h + nx/2).
        const double ml = 3.0 + 2.0 * (xl * h[0] + (nx / 2));
        const double mr = 3.0 + 2.0 * (xr * h[0] + (nx / 2));
        if (mr < -1.0 || ml > fx) continue;
        const int lo = std::max(0, static_cast<int>(std::floor(ml)) - 1);
        const int hi = std::min(fx - 1, static_cast<int>(std::ceil(mr)) + 1);
        // Samples at least one fine step inside both roots are inside (the
        // roots' rounding is ~1e-12 steps, A >= min(1/a^2, 1/b^2) > 0): add
        // without testing; inside() decides the up to 3 samples at each end.
        int in_lo = std::max(lo, static_cast<int>(std::ceil(ml)) + 1);
        int in_hi = std::min(hi, static_cast<int>(std::floor(mr)) - 1);
        if (in_lo > in_hi) {
          in_lo = hi + 1;
          in_hi = hi;
        }
        auto test = [&](int m) {
          if (e.inside(px[m], y, z)) {
            row[m] += e.density;
            m_min = std::min(m_min, m);
            m_max = std::max(m_max, m);
          }
        };
        for (int m = lo; m < in_lo; ++m) test(m);
        if (in_lo <= in_hi) {
          for (int m = in_lo; m <= in_hi; ++m) row[m] += e.density;
          m_min = std::min(m_min, in_lo);
          m_max = std::max(m_max, in_hi);
        }
        for (int m = in_hi + 1; m <= hi; ++m) test(m);
      }
      if (m_max < 0) continue;
      // G[my][i] = sum_{a=-3..3} w_a row[2i + 3 + a]; only i whose window
      // [2i, 2i + 6] meets [m_min, m_max] can be non-zero.
      double* gr = &g[static_cast<size_t>(my) * nx];
      std::fill(gr, gr + nx, 0.0);
      const int i_lo = std::max(0, (m_min - 5) / 2);
      const int i_hi = std::min(nx - 1, m_max / 2);
      ix_lo = std::min(ix_lo, i_lo);
      ix_hi = std::max(ix_hi, i_hi);
      for (int i = i_lo; i <= i_hi; ++i) {
        const double* s = &row[2 * static_cast<size_t>(i)];
        gr[i] = w[0] * s[0] + w[1] * s[1] + w[2] * s[2] + w[3] * s[3] + w[4] * s[4] +
                w[5] * s[5] + w[6] * s[6];
      }
      std::fill(row.begin() + m_min, row.begin() + m_max + 1, 0.0);
      g_valid[my] = 1;
      my_lo = std::min(my_lo, my);
      my_hi = std::max(my_hi, my);
    }
    if (my_hi < 0) continue;

    // Coarse planes this fine plane feeds: k = (mz - 3 - c)/2, c in -3..3.
    int targets[4], taps[4], nt = 0;
    for (int c = -3; c <= 3; ++c) {
      const int t = mz - 3 - c;
      if (t % 2 != 0) continue;
      const int k = t / 2;
      if (k >= klo && k < khi && k < nz) {
        targets[nt] = k;
        taps[nt] = c + 3;
        ++nt;
      }
    }
    if (nt == 0) continue;

    const int j_lo = std::max(0, (my_lo - 5) / 2), j_hi = std::min(ny - 1, my_hi / 2);
    for (int j = j_lo; j <= j_hi; ++j) {
      std::fill(hrow.begin() + ix_lo, hrow.begin() + ix_hi + 1, 0.0);
      bool any = false;
      for (int b = 0; b < 7; ++b) {
        const int my = 2 * j + b;
        if (!g_valid[my]) continue;
        any = true;
        const double* gr = &g[static_cast<size_t>(my) * nx];
        const double wb = w[b];
        for (int i = ix_lo; i <= ix_hi; ++i) hrow[i] += wb * gr[i];
      }
      if (!any) continue;
      for (int t = 0; t < nt; ++t) {
        float* o = out + static_cast<size_t>(nx) * (j + static_cast<size_t>(ny) * targets[t]);
        const double wc = w[taps[t]];
        for (int i = ix_lo; i <= ix_hi; ++i) o[i] += static_cast<float>(wc * hrow[i]);
      }
    }
  }
}

// ---------------------------------------------------------------- projector

// One ray tap of a pixel: the line through q + du u + dv v, weight `weight`.
struct RayTap {
  double du, dv, weight;
};

// Per ellipsoid, the line q + t d in unit-sphere coordinates is alpha + t beta
// with L = S^-1 R(-phi) diag(1/h):
//   alpha = L q - S^-1 R(-phi) p0,  beta = L d,
// and q = xi u + eta v makes alpha = alpha0 + xi Lu + eta Lv.
struct ProjectedEllipsoid {
  Vec3 alpha0, lu, lv, beta;
  double bb;  // beta . beta
  double density;
};

Vec3 to_unit_sphere(const PreparedEllipsoid& e, Vec3 p) {
  const double qx = e.cs * p.x + e.sn * p.y;
  const double qy = -e.sn * p.x + e.cs * p.y;
  return {qx / e.a, qy / e.b, p.z / e.c};
}

Image render(const std::vector<Ellipsoid>& ellipsoids, std::array<int, 3> dims,
             const ViewBasis& basis, int size, double pixel, const std::vector<RayTap>& taps,
             int threads) {
  const std::vector<PreparedEllipsoid> ells = prepare(ellipsoids);
  const std::array<double, 3> h = phantom_half_sizes(dims);
  auto scale = [&](Vec3 p) { return Vec3{p.x / h[0], p.y / h[1], p.z / h[2]}; };
  std::vector<ProjectedEllipsoid> pe;
  pe.reserve(ells.size());
  for (const auto& e : ells) {
    ProjectedEllipsoid p;
    p.alpha0 = -1.0 * to_unit_sphere(e, {e.x0, e.y0, e.z0});
    p.lu = to_unit_sphere(e, scale(basis.u));
    p.lv = to_unit_sphere(e, scale(basis.v));
    p.beta = to_unit_sphere(e, scale(basis.d));
    p.bb = dot(p.beta, p.beta);
    p.density = e.density;
    pe.push_back(p);
  }

  Image img(size, size);
  const int half = size / 2;
  parallel_for(0, size, [&](int r_lo, int r_hi) {
    for (int r = r_lo; r < r_hi; ++r)
      for (int c = 0; c < size; ++c) {
        double sum = 0.0;
        for (const RayTap& tap : taps) {
          const double xi = ((c - half) + tap.du) * pixel;
          const double eta = ((r - half) + tap.dv) * pixel;
          double line = 0.0;
          for (const ProjectedEllipsoid& p : pe) {
            const Vec3 al = p.alpha0 + xi * p.lu + eta * p.lv;
            const double ab = dot(al, p.beta);
            // (alpha.beta)^2 - |beta|^2 (|alpha|^2 - 1) >= 0 when the line meets
            // the sphere; the roots differ by 2 sqrt(disc) / |beta|^2 in t,
            // which is world length since |d| = 1.
            const double disc = ab * ab - p.bb * (dot(al, al) - 1.0);
            if (disc > 0.0) line += p.density * 2.0 * std::sqrt(disc) / p.bb;
          }
          sum += tap.weight * line;
        }
        img.at(c, r) = static_cast<float>(sum);
      }
  }, threads);
  return img;
}

void check_view(std::array<int, 3> dims, const ViewBasis& basis, int size, double pixel) {
  check_dims(dims);
  require(size >= 1 && size <= 65536, "phantom projection: image size must be 1..65536, got " +
                                          std::to_string(size));
  require(std::isfinite(pixel) && pixel > 0,
          "phantom projection: pixel size must be finite and > 0");
  require(std::abs(norm(basis.d) - 1.0) < 1e-9 && std::abs(norm(basis.u) - 1.0) < 1e-9 &&
              std::abs(norm(basis.v) - 1.0) < 1e-9,
          "phantom projection: view basis must be orthonormal (use make_view_basis)");
}

}  // namespace

std::vector<Ellipsoid> head_phantom(PhantomDensities densities) {
  // docs/phantom.md, rows a..j: a, b, c, x0, y0, z0, phi, rho Kak-Slaney, rho high contrast.
  struct Row {
    double a, b, c, x0, y0, z0, phi, rho_ks, rho_hc;
  };
  static constexpr Row kRows[] = {
      {0.69, 0.92, 0.90, 0, 0, 0, 0, 2.00, 1.0},
      {0.6624, 0.874, 0.88, 0, 0, 0, 0, -0.98, -0.8},
      {0.41, 0.16, 0.21, -0.22, 0, -0.25, 108, -0.02, -0.2},
      {0.31, 0.11, 0.22, 0.22, 0, -0.25, 72, -0.02, -0.2},
      {0.21, 0.25, 0.50, 0, 0.35, -0.25, 0, 0.02, 0.2},
      {0.046, 0.046, 0.046, 0, 0.10, -0.25, 0, 0.02, 0.2},
      {0.046, 0.023, 0.02, -0.08, -0.65, -0.25, 0, 0.01, 0.1},
      {0.046, 0.023, 0.02, 0.06, -0.65, -0.25, 90, 0.01, 0.1},
      {0.056, 0.04, 0.10, 0.06, -0.105, 0.625, 90, 0.02, 0.2},
      {0.056, 0.056, 0.10, 0, 0.10, 0.625, 0, -0.02, -0.2},
  };
  std::vector<Ellipsoid> out;
  for (const Row& r : kRows)
    out.push_back({r.a, r.b, r.c, r.x0, r.y0, r.z0, r.phi,
                   densities == PhantomDensities::kKakSlaney ? r.rho_ks : r.rho_hc});
  return out;
}

double phantom_density(const std::vector<Ellipsoid>& ellipsoids, double px, double py,
                       double pz) {
  double sum = 0.0;
  for (const Ellipsoid& e : ellipsoids) {
    const PreparedEllipsoid p(e);
    if (p.inside(px, py, pz)) sum += p.density;
  }
  return sum;
}

Volume voxelise_phantom(const std::vector<Ellipsoid>& ellipsoids, std::array<int, 3> dims,
                        int threads) {
  check_dims(dims);
  check_voxel_count(dims);
  const std::vector<PreparedEllipsoid> ells = prepare(ellipsoids);
  Volume vol;
  vol.dims = dims;
  vol.name = "phantom_" + std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" +
             std::to_string(dims[2]);
  vol.data.assign(vol.voxel_count(), 0.f);
  float* out = vol.data.data();
  // Slabs of coarse z planes: disjoint output, each slab recomputes the six
  // fine planes it shares with its neighbours (cheap next to 2 N / threads).
  parallel_for(0, dims[2], [&](int klo, int khi) { voxelise_slab(ells, dims, klo, khi, out); },
               threads);
  return vol;
}

Volume voxelise_phantom(std::array<int, 3> dims, PhantomDensities densities, int threads) {
  Volume vol = voxelise_phantom(head_phantom(densities), dims, threads);
  vol.name = std::string(densities == PhantomDensities::kKakSlaney ? "head_phantom_kak_slaney_"
                                                                   : "head_phantom_") +
             std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" +
             std::to_string(dims[2]);
  return vol;
}

Image project_phantom(const std::vector<Ellipsoid>& ellipsoids, std::array<int, 3> dims,
                      const ViewBasis& basis, int size, double pixel, int supersample,
                      int threads) {
  check_view(dims, basis, size, pixel);
  require(supersample >= 1 && supersample <= 64,
          "phantom projection: supersample must be 1..64, got " + std::to_string(supersample));
  std::vector<RayTap> taps;
  const int k = supersample;
  for (int b = 0; b < k; ++b)
    for (int a = 0; a < k; ++a)
      taps.push_back({(a + 0.5) / k - 0.5, (b + 0.5) / k - 0.5, 1.0 / (k * k)});
  return render(ellipsoids, dims, basis, size, pixel, taps, threads);
}

Image project_smoothed_phantom(const std::vector<Ellipsoid>& ellipsoids,
                               std::array<int, 3> dims, const ViewBasis& basis, int size,
                               double pixel, int threads) {
  check_view(dims, basis, size, pixel);
  // Offsets t = (a, b, c)/2 voxels, weight w_a w_b w_c; their image-plane
  // shifts (t.u, t.v) in pixels, merged where they coincide (to 1e-9 pixel).
  const auto& w = kPhantomSmoothingWeights;
  std::map<std::pair<int64_t, int64_t>, size_t> seen;
  std::vector<RayTap> taps;
  for (int c = -3; c <= 3; ++c)
    for (int b = -3; b <= 3; ++b)
      for (int a = -3; a <= 3; ++a) {
        const Vec3 t{0.5 * a, 0.5 * b, 0.5 * c};
        const double du = dot(t, basis.u) / pixel, dv = dot(t, basis.v) / pixel;
        const double wt = w[a + 3] * w[b + 3] * w[c + 3];
        const auto key = std::make_pair(std::llround(du * 1e9), std::llround(dv * 1e9));
        const auto [it, fresh] = seen.emplace(key, taps.size());
        if (fresh)
          taps.push_back({du, dv, wt});
        else
          taps[it->second].weight += wt;
      }
  return render(ellipsoids, dims, basis, size, pixel, taps, threads);
}

}  // namespace fwvr
