#pragma once
// A band quantised to 16-bit integers with its own scale (the paper's
// streaming format): every real and imaginary component x of the Hermitian
// half array becomes q = round(x / scale), |q| <= 32767, with
// scale = max |component| / 32767 (scale = 0 for an all-zero band). Decoding
// is x' = q * scale (in float), so per component
//   |x - x'| <= scale / 2 + 2^-24 |x'|  <= 0.502 scale,
// the second term being the float rounding of the product (|q| <= 32767).
// Every value of the stored half array is quantised independently, including
// the self-conjugate columns k1 = 0 and L/2.

#include <cstdint>
#include <vector>

#include "common/wavelet_bands.h"

namespace fwvr {

struct QuantisedBand {
  int level = 0;                          // j >= 1 (the approximation carries J)
  BandKind kind = BandKind::kApproximation;
  int size = 0;                           // L_j, the band's HalfSpectrum size
  float scale = 0.f;                      // world units of one step
  std::vector<int16_t> values;            // 2 * L * (L/2 + 1): re, im, row-major as HalfSpectrum
};

}  // namespace fwvr
