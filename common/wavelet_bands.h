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
  Wavelet wavelet = kDefaultWavelet;
  int size = 0;    // M, of A_0
  int levels = 0;  // J
  HalfSpectrum approximation;                     // A_J, size M / 2^J
  std::vector<std::array<HalfSpectrum, 3>> details;  // details[j - 1] = {D1, D2, D3} of level j
};

// One band of a stream: which of WaveletBands it is, and its size.
struct BandSlot {
  int level = 0;
  BandKind kind = BandKind::kApproximation;
  int size = 0;  // L = M / 2^level
};

// The streaming order (docs/method.md section 3), the one place it
// is written: A_J, then D1, D2, D3 of level J, of level J - 1, ..., down to
// `finest_level` (J + 1: the approximation alone), for an M x M slice.
inline std::vector<BandSlot> stream_order(int size, int levels, int finest_level) {
  std::vector<BandSlot> order{{levels, BandKind::kApproximation, size >> levels}};
  for (int j = levels; j >= finest_level; --j) {
    for (BandKind k : {BandKind::kDetail1, BandKind::kDetail2, BandKind::kDetail3}) order.push_back({j, k, size >> j});
  }
  return order;
}

// The band of `bands` a slot names.
inline const HalfSpectrum& band_of(const WaveletBands& bands, const BandSlot& slot) {
  if (slot.kind == BandKind::kApproximation) return bands.approximation;
  return bands.details.at(slot.level - 1).at(static_cast<int>(slot.kind) - 1);
}

}  // namespace fwvr
