#pragma once
// A band quantised to 16-bit integers with its own scale (the paper's
// streaming format): every real and imaginary component x of the Hermitian
// half array becomes q = round(x / scale), |q| <= 32767, with
// scale = max |component| / 32767 (scale = 0 for an all-zero band). Decoding
// is x' = q * scale, so |x - x'| <= scale / 2 per component.

#include <cstdint>
#include <vector>

#include "common/wavelet_bands.h"

namespace fwvr {

struct QuantisedBand {
  int level = 0;                          // j (the approximation carries J)
  BandKind kind = BandKind::kApproximation;
  int size = 0;                           // L_j, the band's HalfSpectrum size
  float scale = 0.f;                      // world units of one step
  std::vector<int16_t> values;            // 2 * L * (L/2 + 1): re, im, row-major as HalfSpectrum
};

}  // namespace fwvr
