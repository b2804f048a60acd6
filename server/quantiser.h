#pragma once
// Quantiser (server side): HalfSpectrum band -> QuantisedBand, see
// common/quantised_band.h for the format and its error bound.

#include "common/half_spectrum.h"
#include "common/quantised_band.h"

namespace fwvr {

// Throws fwvr::Error for an empty band, level < 1, an invalid kind, or a
// non-finite component (a scale could not represent it).
QuantisedBand quantise_band(const HalfSpectrum& band, int level, BandKind kind);

}  // namespace fwvr
