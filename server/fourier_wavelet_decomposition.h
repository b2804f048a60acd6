#pragma once
// Fourier-wavelet decomposition (FWD) of a slice, entirely on Hermitian half
// arrays (method.md section 2):
//   A_{j+1} = D(conj(H~H~) . A_j), D1 = D(conj(H~G~) . A_j), ...,
//   D(Y)[k1, k2] = 1/4 sum_{a,b in {0,1}} Y[k1 + a L/2, k2 + b L/2],
// with level-j filters H~_{L_j}[k] = H~_M[2^j k].

#include "common/half_spectrum.h"
#include "common/wavelet_bands.h"
#include "common/wavelet_filters.h"

namespace fwvr {

// Decomposes A_0 (size M == bank.size) to depth `levels`; check_levels() first.
WaveletBands fourier_wavelet_decompose(const HalfSpectrum& a0, const FilterBank& bank, int levels);

}  // namespace fwvr
