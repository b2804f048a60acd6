#pragma once
// Fourier-wavelet decomposition (FWD) of a slice, entirely on Hermitian half
// arrays (docs/method.md section 2):
//   A_{j+1} = D(conj(H~H~) . A_j), D1 = D(conj(H~G~) . A_j), ...,
//   D(Y)[k1, k2] = 1/4 sum_{a,b in {0,1}} Y[k1 + a L/2, k2 + b L/2],
// with level-j filters H~_{L_j}[k] = H~_M[2^j k] read from the bank's M-length
// tables (never recomputed). The first filter factor acts on the column
// frequency k1 (u), the second on the row frequency k2 (v); band order as in
// common/wavelet_bands.h. Entries with k1 > L/2 come from Hermitian symmetry
// (HalfSpectrum::full); only the stored half of each output is computed.
// In the spatial domain this is the periodic correlation-and-downsample
//   a_{j+1}[r][c] = sum_{m1, m2} h~[m1] h~[m2] a_j[2r + m2][2c + m1]
// (tests/server/fourier_wavelet_decomposition_test.cpp checks it by brute force).

#include "common/half_spectrum.h"
#include "common/wavelet_bands.h"
#include "common/wavelet_filters.h"

namespace fwvr {

// Decomposes A_0 (size M == bank.size) to depth `levels` (0 gives A_0 back,
// no details). Throws fwvr::Error when the sizes differ or check_levels()
// refuses the depth.
WaveletBands fourier_wavelet_decompose(const HalfSpectrum& a0, const FilterBank& bank, int levels);

}  // namespace fwvr
