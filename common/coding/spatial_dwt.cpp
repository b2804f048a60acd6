#include "common/coding/spatial_dwt.h"

#include <cassert>
#include <vector>

namespace fwvr::coding {
namespace {

constexpr double kA = -1.586134342059924, kB = -0.052980118572961, kG = 0.882911075530934,
                 kE = 0.443506852043971, kZ = 1.149604398860241;

// x: n values (n even), in place; t: scratch of n.
void forward_1d(double* x, int n, double* t) {
  const int h = n / 2;
  double* s = t;
  double* d = t + h;
  for (int i = 0; i < h; ++i) s[i] = x[2 * i], d[i] = x[2 * i + 1];
  for (int i = 0; i < h; ++i) d[i] += kA * (s[i] + s[(i + 1) % h]);
  for (int i = 0; i < h; ++i) s[i] += kB * (d[(i + h - 1) % h] + d[i]);
  for (int i = 0; i < h; ++i) d[i] += kG * (s[i] + s[(i + 1) % h]);
  for (int i = 0; i < h; ++i) s[i] += kE * (d[(i + h - 1) % h] + d[i]);
  for (int i = 0; i < h; ++i) x[i] = s[i] * kZ, x[h + i] = d[i] / kZ;
}

void inverse_1d(double* x, int n, double* t) {
  const int h = n / 2;
  double* s = t;
  double* d = t + h;
  for (int i = 0; i < h; ++i) s[i] = x[i] / kZ, d[i] = x[h + i] * kZ;
  for (int i = 0; i < h; ++i) s[i] -= kE * (d[(i + h - 1) % h] + d[i]);
  for (int i = 0; i < h; ++i) d[i] -= kG * (s[i] + s[(i + 1) % h]);
  for (int i = 0; i < h; ++i) s[i] -= kB * (d[(i + h - 1) % h] + d[i]);
  for (int i = 0; i < h; ++i) d[i] -= kA * (s[i] + s[(i + 1) % h]);
  for (int i = 0; i < h; ++i) x[2 * i] = s[i], x[2 * i + 1] = d[i];
}

// One 2-D level on the top-left n x n of the L-wide array a.
void level_2d(float* a, int L, int n, bool inverse) {
  std::vector<double> line(n), t(n);
  auto rows = [&] {
    for (int r = 0; r < n; ++r) {
      float* row = a + static_cast<size_t>(r) * L;
      for (int c = 0; c < n; ++c) line[c] = row[c];
      inverse ? inverse_1d(line.data(), n, t.data()) : forward_1d(line.data(), n, t.data());
      for (int c = 0; c < n; ++c) row[c] = static_cast<float>(line[c]);
    }
  };
  auto columns = [&] {
    for (int c = 0; c < n; ++c) {
      for (int r = 0; r < n; ++r) line[r] = a[static_cast<size_t>(r) * L + c];
      inverse ? inverse_1d(line.data(), n, t.data()) : forward_1d(line.data(), n, t.data());
      for (int r = 0; r < n; ++r) a[static_cast<size_t>(r) * L + c] = static_cast<float>(line[r]);
    }
  };
  if (inverse) {
    columns();
    rows();
  } else {
    rows();
    columns();
  }
}

// 1-D energy of the synthesis of a unit coefficient at position 0 of the
// low band (high = false) or the high band of `level`, through levels level..1.
double energy_1d(int L, int level, bool high) {
  std::vector<double> x(L, 0.0), t(L);
  const int n = L >> level;
  x[high ? n : 0] = 1.0;
  for (int l = level; l >= 1; --l) inverse_1d(x.data(), L >> (l - 1), t.data());
  double e = 0;
  for (double v : x) e += v * v;
  return e;
}

}  // namespace

void spatial_dwt_forward(float* a, int L, int levels) {
  assert(levels >= 0 && (L >> levels) >= 1 && ((L >> levels) << levels) == L);
  for (int l = 0; l < levels; ++l) level_2d(a, L, L >> l, false);
}

void spatial_dwt_inverse(float* a, int L, int levels) {
  assert(levels >= 0 && (L >> levels) >= 1 && ((L >> levels) << levels) == L);
  for (int l = levels - 1; l >= 0; --l) level_2d(a, L, L >> l, true);
}

SpatialBandRect spatial_band_rect(int L, int level, BandKind kind) {
  const int n = L >> level;
  switch (kind) {
    case BandKind::kApproximation: return {0, 0, n};
    case BandKind::kDetail1: return {0, n, n};
    case BandKind::kDetail2: return {n, 0, n};
    case BandKind::kDetail3: return {n, n, n};
  }
  return {0, 0, n};
}

double spatial_band_energy(int L, int levels, int level, BandKind kind) {
  // Low along an axis: the low band of `level` synthesised through levels
  // level..1, which for the approximation (level == levels) is its own low
  // band; for a detail band of level l the low axis is that level's low band
  // (an impulse there is the level-l low function).
  assert(level >= 1 && level <= levels);
  (void)levels;  // (the coarser levels do not touch a band of `level`)
  const double low = energy_1d(L, level, false);
  const double high = energy_1d(L, level, true);
  switch (kind) {
    case BandKind::kApproximation: return low * low;
    case BandKind::kDetail1:
    case BandKind::kDetail2: return low * high;
    case BandKind::kDetail3: return high * high;
  }
  return 1.0;
}

}  // namespace fwvr::coding
