#include "client/dequantiser.h"

#include <cassert>
#include <cmath>
#include <cstdint>

#include "common/error.h"

namespace fwvr {

HalfSpectrum dequantise_band(const QuantisedBand& band) {
  require(band.level >= 1, "dequantiser: band level must be >= 1, got " + std::to_string(band.level));
  // The kind is an enum value: band_from_message (the wire edge) checks it.
  assert(static_cast<int>(band.kind) >= 0 && static_cast<int>(band.kind) <= 3);
  require(band.size >= 2 && band.size % 2 == 0,
          "dequantiser: band size must be even and >= 2, got " + std::to_string(band.size));
  const uint64_t expected = 2ull * static_cast<uint64_t>(band.size) * (static_cast<uint64_t>(band.size) / 2 + 1);
  require(band.values.size() == expected,
          "dequantiser: band of size " + std::to_string(band.size) + " carries " +
              std::to_string(band.values.size()) + " values, expected " + std::to_string(expected));
  require(std::isfinite(band.scale) && band.scale >= 0.f,
          "dequantiser: band scale must be finite and >= 0, got " + std::to_string(band.scale));
  bool has_min = false;
  for (int16_t q : band.values) has_min |= q == INT16_MIN;
  require(!has_min, "dequantiser: value -32768 is outside the format's range [-32767, 32767]");

  HalfSpectrum out(band.size);
  float* x = reinterpret_cast<float*>(out.data());
  const float s = band.scale;
  for (size_t i = 0; i < band.values.size(); ++i) x[i] = static_cast<float>(band.values[i]) * s;
  return out;
}

}  // namespace fwvr
