#pragma once
// Dequantiser (client side): QuantisedBand -> HalfSpectrum, x' = q * scale
// (common/quantised_band.h). The band comes from the network, so it is checked
// before anything is allocated: level >= 1, kind in 0..3, size even and >= 2,
// values.size() == 2 L (L/2 + 1), scale finite and >= 0, every |q| <= 32767;
// fwvr::Error otherwise.

#include "common/half_spectrum.h"
#include "common/quantised_band.h"

namespace fwvr {

HalfSpectrum dequantise_band(const QuantisedBand& band);

}  // namespace fwvr
