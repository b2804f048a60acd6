#include "server/quantiser.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>

#include "common/error.h"

namespace fwvr {

QuantisedBand quantise_band(const HalfSpectrum& band, int level, BandKind kind) {
  require(!band.empty(), "quantiser: empty band");
  require(level >= 1, "quantiser: band level must be >= 1, got " + std::to_string(level));
  assert(static_cast<int>(kind) >= 0 && static_cast<int>(kind) <= 3);  // BandKind values only
  const size_t n = 2 * band.count();
  const float* x = reinterpret_cast<const float*>(band.data());
  float max_abs = 0.f;
  for (size_t i = 0; i < n; ++i) max_abs = std::max(max_abs, std::fabs(x[i]));
  require(std::isfinite(max_abs), "quantiser: band of level " + std::to_string(level) + " has a non-finite value");
  bool has_nan = false;  // std::max drops NaN when it is the second argument
  for (size_t i = 0; i < n; ++i) has_nan |= std::isnan(x[i]);
  require(!has_nan, "quantiser: band of level " + std::to_string(level) + " has a NaN");

  QuantisedBand q;
  q.level = level;
  q.kind = kind;
  q.size = band.size();
  q.values.assign(n, 0);
  if (max_abs == 0.f) return q;  // scale 0: all-zero band
  float scale = max_abs / 32767.f;
  if (scale == 0.f) scale = std::numeric_limits<float>::denorm_min();  // max_abs below 32767 denormals
  q.scale = scale;
  // Rounding in double: x / scale is then exact to 1e-16, so |x/scale - q| <= 1/2
  // up to that; the clamp only catches max_abs / scale = 32767 + O(1e-7).
  const double inv = 1.0 / static_cast<double>(scale);
  int16_t* out = q.values.data();
  for (size_t i = 0; i < n; ++i) {
    const double v = std::nearbyint(static_cast<double>(x[i]) * inv);
    out[i] = static_cast<int16_t>(std::clamp(v, -32767.0, 32767.0));
  }
  return q;
}

}  // namespace fwvr
