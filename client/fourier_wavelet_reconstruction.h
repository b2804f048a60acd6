#pragma once
// Fourier-wavelet reconstruction (FWR) on Hermitian half arrays.
//
// Pyramidal: A_j = HH . U(A_{j+1}) + HG . U(D1) + GH . U(D2) + GG . U(D3),
// U tiling the array 2 x 2, level by level (the reference).
//
// Nonpyramidal (what the client does, method.md section 2): every band goes to
// full resolution in one step with precomputed separable 1-D tables,
//   Phi_J[k] = prod_{i<J} H_M[2^i k mod M],
//   Psi_j[k] = G_M[2^{j-1} k mod M] prod_{i<j-1} H_M[2^i k mod M],
// contribution[k1, k2] = B[k1 mod L_j, k2 mod L_j] . F1[k1] . F2[k2], added into
// a full-resolution M x M half-array accumulator.

#include <vector>

#include "common/half_spectrum.h"
#include "common/wavelet_bands.h"
#include "common/wavelet_filters.h"

namespace fwvr {

// Full pyramidal reconstruction of A_0 from all bands.
HalfSpectrum reconstruct_pyramidal(const WaveletBands& bands, const FilterBank& bank);

class NonpyramidalReconstructor {
 public:
  // Precomputes Phi_j and Psi_j for j = 1..levels at size bank.size.
  NonpyramidalReconstructor(const FilterBank& bank, int levels);

  int size() const { return size_; }
  int levels() const { return levels_; }

  // acc += contribution of band `kind` of level `level` (1..J; the
  // approximation must be of level J). `band.size()` must be M / 2^level.
  void add(HalfSpectrum& acc, int level, BandKind kind, const HalfSpectrum& band) const;

 private:
  int size_ = 0;
  int levels_ = 0;
  std::vector<std::vector<cfloat>> phi_;  // phi_[j], j = 0..J (phi_[0] = 1)
  std::vector<std::vector<cfloat>> psi_;  // psi_[j], j = 1..J (psi_[0] unused)
};

}  // namespace fwvr
