#pragma once
// The Fourier-wavelet decomposition of one slice: A_J and the detail bands of
// levels 1..J, each a HalfSpectrum of size L_j = M / 2^j (common/half_spectrum.h).
// Band index: 0 = approximation A, 1..3 = details. With the slice stored as
// X[k1 (column frequency, u), k2 (row frequency, v)]:
//   D1 = D(conj(H~(k2) G~(k1)) A)  high-pass along u (across columns), low along v,
//   D2 = D(conj(G~(k2) H~(k1)) A)  high-pass along rows (v),
//   D3 = D(conj(G~(k2) G~(k1)) A)  high-pass along both.

#include <array>
#include <vector>

#include "common/half_spectrum.h"
#include "common/wavelet_filters.h"

namespace fwvr {

enum class BandKind { kApproximation = 0, kDetail1 = 1, kDetail2 = 2, kDetail3 = 3 };

struct WaveletBands {
  Wavelet wavelet = Wavelet::kHaar;
  int size = 0;    // M, of A_0
  int levels = 0;  // J
  HalfSpectrum approximation;                     // A_J, size M / 2^J
  std::vector<std::array<HalfSpectrum, 3>> details;  // details[j - 1] = {D1, D2, D3} of level j
};

}  // namespace fwvr
