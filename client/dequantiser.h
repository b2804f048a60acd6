#pragma once
// Dequantiser (client side): QuantisedBand -> HalfSpectrum. Throws
// fwvr::Error when the band's size or value count is inconsistent (it comes
// from the network).

#include "common/half_spectrum.h"
#include "common/quantised_band.h"

namespace fwvr {

HalfSpectrum dequantise_band(const QuantisedBand& band);

}  // namespace fwvr
