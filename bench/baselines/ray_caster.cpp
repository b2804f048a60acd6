#include "bench/baselines/ray_caster.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "common/error.h"
#include "common/parallel.h"

namespace fwvr {
namespace {

constexpr int kTile = 8;                 // pixels per tile side
constexpr std::int64_t kBlock = 32;      // samples per ray and step of a tile's lockstep march
constexpr double kParallelAxis = 1e-12;  // |d_a / s_a| below this: the ray is parallel to axis a's faces

// Everything a ray needs that does not depend on the pixel, in continuous
// index units (g_a = x_a / s_a + N_a/2).
struct ViewSetup {
  int n[3];            // N_a
  double half[3];      // N_a / 2 (integer division)
  double col[3];       // d g_a / d column = s u_a / s_a
  double row[3];       // d g_a / d row    = s v_a / s_a
  double e[3];         // d g_a / d t      = d_a / s_a
  double inv_e[3];     // 1 / e_a, 0 when the axis is parallel
  bool parallel[3];    // |e_a| < kParallelAxis
  double de[3];        // g step per sample = h e_a
  double h;            // world step
  double inv_h;
  std::ptrdiff_t sy, sz;  // strides of j and k in the data array
  const float* data;
};

// Segment [t0, t1] of the line g0 + t e inside the box lo_a < g_a < hi_a
// (slab method). Returns false when the line misses the box. For an axis the
// ray is parallel to, `closed` decides whether g0_a on a face counts as
// inside (interior box: yes, its faces are still sampled exactly; support
// box: no, the field is zero there).
bool clip(const ViewSetup& v, const double g0[3], const double lo[3], const double hi[3], bool closed,
          double& t0, double& t1) {
  t0 = -std::numeric_limits<double>::infinity();
  t1 = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (v.parallel[a]) {
      const bool inside = closed ? (g0[a] >= lo[a] && g0[a] <= hi[a]) : (g0[a] > lo[a] && g0[a] < hi[a]);
      if (!inside) return false;
      continue;
    }
    double ta = (lo[a] - g0[a]) * v.inv_e[a];
    double tb = (hi[a] - g0[a]) * v.inv_e[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  return t0 <= t1;
}

// Lattice samples t_k = (k + 1/2) h inside [t0, t1]: k in [first, last].
void sample_range(const ViewSetup& v, double t0, double t1, std::int64_t& first, std::int64_t& last) {
  first = static_cast<std::int64_t>(std::ceil(t0 * v.inv_h - 0.5));
  last = static_cast<std::int64_t>(std::floor(t1 * v.inv_h - 0.5));
}

// Trilinear value with every corner checked (zero outside the grid): the
// few samples per ray between the support box and the interior box.
inline float trilinear_checked(const ViewSetup& v, double gx, double gy, double gz) {
  const double fx0 = std::floor(gx), fy0 = std::floor(gy), fz0 = std::floor(gz);
  const int i = static_cast<int>(fx0), j = static_cast<int>(fy0), k = static_cast<int>(fz0);
  const float fx = static_cast<float>(gx - fx0), fy = static_cast<float>(gy - fy0),
              fz = static_cast<float>(gz - fz0);
  auto at = [&](int a, int b, int c) -> float {
    if (static_cast<unsigned>(a) >= static_cast<unsigned>(v.n[0]) ||
        static_cast<unsigned>(b) >= static_cast<unsigned>(v.n[1]) ||
        static_cast<unsigned>(c) >= static_cast<unsigned>(v.n[2]))
      return 0.f;
    return v.data[a + v.sy * b + v.sz * c];
  };
  const float c00 = at(i, j, k) + fx * (at(i + 1, j, k) - at(i, j, k));
  const float c10 = at(i, j + 1, k) + fx * (at(i + 1, j + 1, k) - at(i, j + 1, k));
  const float c01 = at(i, j, k + 1) + fx * (at(i + 1, j, k + 1) - at(i, j, k + 1));
  const float c11 = at(i, j + 1, k + 1) + fx * (at(i + 1, j + 1, k + 1) - at(i, j + 1, k + 1));
  const float c0 = c00 + fy * (c10 - c00);
  const float c1 = c01 + fy * (c11 - c01);
  return c0 + fz * (c1 - c0);
}

// Sum of the trilinear samples k = first + m, m in [0, count), all inside the
// interior box [0, N_a - 1] (all 8 corners exist). The lower corner is
// clamped to [0, N_a - 2] so that a sample rounded a hair outside the box
// reads valid memory; its weight then lies within 1e-12 of [0, 1].
inline double trilinear_run(const ViewSetup& v, const double g0[3], std::int64_t first, std::int64_t count) {
  if (count <= 0) return 0.0;
  const double tf = (static_cast<double>(first) + 0.5) * v.h;
  const double bx = g0[0] + tf * v.e[0], by = g0[1] + tf * v.e[1], bz = g0[2] + tf * v.e[2];
  const double dx = v.de[0], dy = v.de[1], dz = v.de[2];
  const int mx = v.n[0] - 2, my = v.n[1] - 2, mz = v.n[2] - 2;
  const std::ptrdiff_t sy = v.sy, sz = v.sz;
  const float* data = v.data;
  double sum = 0.0;
  for (std::int64_t m = 0; m < count; ++m) {
    const double jm = static_cast<double>(m);
    const double gx = bx + jm * dx, gy = by + jm * dy, gz = bz + jm * dz;
    // Truncation is floor for g >= 0; rounding below 0 truncates to 0 too.
    const int i = std::min(std::max(static_cast<int>(gx), 0), mx);
    const int j = std::min(std::max(static_cast<int>(gy), 0), my);
    const int k = std::min(std::max(static_cast<int>(gz), 0), mz);
    const float fx = static_cast<float>(gx - i), fy = static_cast<float>(gy - j), fz = static_cast<float>(gz - k);
    const float* p = data + i + sy * j + sz * k;
    const float* q = p + sy;
    const float* r = p + sz;
    const float* w = q + sz;
    const float c00 = p[0] + fx * (p[1] - p[0]);
    const float c10 = q[0] + fx * (q[1] - q[0]);
    const float c01 = r[0] + fx * (r[1] - r[0]);
    const float c11 = w[0] + fx * (w[1] - w[0]);
    const float c0 = c00 + fy * (c10 - c00);
    const float c1 = c01 + fy * (c11 - c01);
    sum += c0 + fz * (c1 - c0);
  }
  return sum;
}

double trilinear_checked_run(const ViewSetup& v, const double g0[3], std::int64_t first, std::int64_t last) {
  double sum = 0.0;
  for (std::int64_t k = first; k <= last; ++k) {
    const double t = (static_cast<double>(k) + 0.5) * v.h;
    sum += trilinear_checked(v, g0[0] + t * v.e[0], g0[1] + t * v.e[1], g0[2] + t * v.e[2]);
  }
  return sum;
}

// The samples of one ray: lattice indices [first, last] inside the support
// box, of which [in_first, in_last] lie inside the interior box (empty:
// in_first > in_last). No samples: first > last.
struct RaySpan {
  double g0[3];
  std::int64_t first = 0, last = -1, in_first = 0, in_last = -1;
  double sum = 0;
};

// Trilinear: support box (-1, N_a), interior box [0, N_a - 1] (empty when
// some N_a < 2).
void trilinear_span(const ViewSetup& v, RaySpan& span) {
  const double slo[3] = {-1.0, -1.0, -1.0};
  const double shi[3] = {double(v.n[0]), double(v.n[1]), double(v.n[2])};
  double t0, t1;
  if (!clip(v, span.g0, slo, shi, false, t0, t1)) return;
  sample_range(v, t0, t1, span.first, span.last);
  if (span.first > span.last) return;
  if (v.n[0] >= 2 && v.n[1] >= 2 && v.n[2] >= 2) {
    const double ilo[3] = {0.0, 0.0, 0.0};
    const double ihi[3] = {double(v.n[0] - 1), double(v.n[1] - 1), double(v.n[2] - 1)};
    double u0, u1;
    if (clip(v, span.g0, ilo, ihi, true, u0, u1)) {
      std::int64_t a, b;
      sample_range(v, u0, u1, a, b);
      span.in_first = std::max(a, span.first);
      span.in_last = std::min(b, span.last);
    }
  }
}

// Adds the trilinear samples k in [lo, hi] of the ray to span.sum.
void trilinear_block(const ViewSetup& v, RaySpan& span, std::int64_t lo, std::int64_t hi) {
  lo = std::max(lo, span.first);
  hi = std::min(hi, span.last);
  if (lo > hi) return;
  if (span.in_first > span.in_last || span.in_last < lo || span.in_first > hi) {
    span.sum += trilinear_checked_run(v, span.g0, lo, hi);
    return;
  }
  const std::int64_t a = std::max(lo, span.in_first), b = std::min(hi, span.in_last);
  span.sum += trilinear_checked_run(v, span.g0, lo, a - 1);
  span.sum += trilinear_run(v, span.g0, a, b - a + 1);
  span.sum += trilinear_checked_run(v, span.g0, b + 1, hi);
}

// Nearest: support and interior coincide (the index box [-1/2, N_a - 1/2));
// round(g) is clamped into the grid against rounding at the faces.
void nearest_span(const ViewSetup& v, RaySpan& span) {
  const double lo[3] = {-0.5, -0.5, -0.5};
  const double hi[3] = {v.n[0] - 0.5, v.n[1] - 0.5, v.n[2] - 0.5};
  double t0, t1;
  if (!clip(v, span.g0, lo, hi, false, t0, t1)) return;
  sample_range(v, t0, t1, span.first, span.last);
}

void nearest_block(const ViewSetup& v, RaySpan& span, std::int64_t lo, std::int64_t hi) {
  lo = std::max(lo, span.first);
  hi = std::min(hi, span.last);
  if (lo > hi) return;
  const double tf = (static_cast<double>(lo) + 0.5) * v.h;
  // +1/2 folded into the base: truncation of g + 1/2 >= 0 is round-half-up.
  const double bx = span.g0[0] + tf * v.e[0] + 0.5, by = span.g0[1] + tf * v.e[1] + 0.5,
               bz = span.g0[2] + tf * v.e[2] + 0.5;
  const int mx = v.n[0] - 1, my = v.n[1] - 1, mz = v.n[2] - 1;
  double sum = 0.0;
  const std::int64_t count = hi - lo + 1;
  for (std::int64_t m = 0; m < count; ++m) {
    const double jm = static_cast<double>(m);
    const int i = std::min(std::max(static_cast<int>(bx + jm * v.de[0]), 0), mx);
    const int j = std::min(std::max(static_cast<int>(by + jm * v.de[1]), 0), my);
    const int k = std::min(std::max(static_cast<int>(bz + jm * v.de[2]), 0), mz);
    sum += v.data[i + v.sy * j + v.sz * k];
  }
  span.sum += sum;
}

void check_inputs(const Volume& volume, const ViewBasis& basis, int size, double pixel,
                  const RayCastOptions& options) {
  require(size >= 1 && size <= 16384, "ray_cast: image size must be in [1, 16384], got " + std::to_string(size));
  require(std::isfinite(pixel) && pixel > 0, "ray_cast: pixel size must be a positive finite number");
  for (int a = 0; a < 3; ++a) {
    require(volume.dims[a] >= 1, "ray_cast: empty volume (dimension " + std::to_string(a) + " is " +
                                     std::to_string(volume.dims[a]) + ")");
    require(std::isfinite(volume.spacing[a]) && volume.spacing[a] > 0,
            "ray_cast: voxel spacing must be positive and finite");
  }
  require(volume.data.size() == volume.voxel_count(),
          "ray_cast: volume holds " + std::to_string(volume.data.size()) + " values, its dims say " +
              std::to_string(volume.voxel_count()));
  require(std::isfinite(options.step) && options.step >= 1e-4 && options.step <= 0.5,
          "ray_cast: step must be in [1e-4, 0.5] voxels");
  const Vec3 axes[3] = {basis.d, basis.u, basis.v};
  for (int a = 0; a < 3; ++a) {
    require(std::isfinite(axes[a].x) && std::isfinite(axes[a].y) && std::isfinite(axes[a].z) &&
                std::abs(norm(axes[a]) - 1.0) < 1e-6,
            "ray_cast: view basis vectors must be finite unit vectors (use make_view_basis)");
    require(std::abs(dot(axes[a], axes[(a + 1) % 3])) < 1e-6, "ray_cast: view basis must be orthogonal");
  }
}

}  // namespace

Image ray_cast(const Volume& volume, const ViewBasis& basis, int size, double pixel,
               const RayCastOptions& options) {
  check_inputs(volume, basis, size, pixel, options);

  ViewSetup v{};
  for (int a = 0; a < 3; ++a) {
    const double s = volume.spacing[a];
    v.n[a] = volume.dims[a];
    v.half[a] = static_cast<double>(volume.dims[a] / 2);
    v.col[a] = pixel * basis.u[a] / s;
    v.row[a] = pixel * basis.v[a] / s;
    v.e[a] = basis.d[a] / s;
    v.parallel[a] = std::abs(v.e[a]) < kParallelAxis;
    v.inv_e[a] = v.parallel[a] ? 0.0 : 1.0 / v.e[a];
  }
  v.h = options.step * finest_spacing(volume.spacing);
  v.inv_h = 1.0 / v.h;
  for (int a = 0; a < 3; ++a) {
    v.de[a] = v.h * v.e[a];
    if (v.parallel[a]) v.e[a] = v.de[a] = 0.0;  // constant index along the ray
  }
  v.sy = volume.dims[0];
  v.sz = static_cast<std::ptrdiff_t>(volume.dims[0]) * volume.dims[1];
  v.data = volume.data.data();

  Image image(size, size);
  const int tile_rows = (size + kTile - 1) / kTile;
  const int threads = std::min(options.threads > 0 ? options.threads : default_thread_count(), tile_rows);
  const bool trilinear = options.sampling == RaySampling::kTrilinear;
  const int centre = size / 2;

  // Worker w renders tile rows w, w + threads, w + 2 threads, ... A tile's
  // rays share the lattice t_k, so they are marched together, kBlock samples
  // at a time: the voxels of the beam at the current depth stay in cache for
  // all of them (marching one whole ray after the other reloads the beam from
  // memory for every ray once the volume outgrows the caches).
  parallel_for(
      0, threads,
      [&](int lo, int hi) {
        std::vector<RaySpan> spans(kTile * kTile);
        for (int w = lo; w < hi; ++w)
          for (int tr = w; tr < tile_rows; tr += threads)
            for (int tc = 0; tc < size; tc += kTile) {
              const int r_end = std::min(size, (tr + 1) * kTile), c_end = std::min(size, tc + kTile);
              std::int64_t k_lo = std::numeric_limits<std::int64_t>::max();
              std::int64_t k_hi = std::numeric_limits<std::int64_t>::min();
              int count = 0;
              for (int r = tr * kTile; r < r_end; ++r)
                for (int c = tc; c < c_end; ++c) {
                  RaySpan& sp = spans[count++];
                  sp = RaySpan{};
                  const double dc = c - centre, dr = r - centre;
                  for (int a = 0; a < 3; ++a) sp.g0[a] = v.half[a] + dc * v.col[a] + dr * v.row[a];
                  trilinear ? trilinear_span(v, sp) : nearest_span(v, sp);
                  if (sp.first <= sp.last) {
                    k_lo = std::min(k_lo, sp.first);
                    k_hi = std::max(k_hi, sp.last);
                  }
                }
              for (std::int64_t k = k_lo; k <= k_hi; k += kBlock)
                for (int i = 0; i < count; ++i)
                  trilinear ? trilinear_block(v, spans[i], k, k + kBlock - 1)
                            : nearest_block(v, spans[i], k, k + kBlock - 1);
              int i = 0;
              for (int r = tr * kTile; r < r_end; ++r)
                for (int c = tc; c < c_end; ++c) image.at(c, r) = static_cast<float>(spans[i++].sum * v.h);
            }
      },
      threads);
  return image;
}

}  // namespace fwvr
