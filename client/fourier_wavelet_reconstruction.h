#pragma once
// Fourier-wavelet reconstruction (FWR) on Hermitian half arrays.
//
// Pyramidal: A_j = HH . U(A_{j+1}) + HG . U(D1) + GH . U(D2) + GG . U(D3),
// U tiling the array 2 x 2, level by level (the reference). The first factor
// acts on the column frequency k1 (u), the second on the row frequency k2 (v);
// D1 is high-pass along u (common/wavelet_bands.h), so its filter is G(k1) H(k2).
//
// Nonpyramidal (what the client does, docs/method.md section 2): every band goes to
// full resolution in one step with precomputed separable 1-D tables,
//   Phi_J[k] = prod_{i<J} H_M[2^i k mod M],
//   Psi_j[k] = G_M[2^{j-1} k mod M] prod_{i<j-1} H_M[2^i k mod M],
// contribution[k1, k2] = B[k1 mod L_j, k2 mod L_j] . F1[k1] . F2[k2], added into
// a full-resolution M x M half-array accumulator (F1 = Psi_j for D1, D3,
// Phi_j otherwise; F2 = Psi_j for D2, D3). The band is read through
// Hermitian symmetry (HalfSpectrum::full); the inner loop runs over k1 in
// chunks of L_j with a branch-free multiply-add on interleaved floats.

#include <vector>

#include "common/half_spectrum.h"
#include "common/wavelet_bands.h"
#include "common/wavelet_filters.h"

namespace fwvr {

// Full pyramidal reconstruction of A_0 from all bands (throws fwvr::Error for
// bands whose sizes do not fit bank.size and bands.levels).
HalfSpectrum reconstruct_pyramidal(const WaveletBands& bands, const FilterBank& bank);

class NonpyramidalReconstructor {
 public:
  // Precomputes Phi_j and Psi_j for j = 1..levels at size bank.size
  // (check_levels first). Tables are products of the float bank entries
  // formed in double and rounded once.
  NonpyramidalReconstructor(const FilterBank& bank, int levels);

  int size() const { return size_; }
  int levels() const { return levels_; }

  // acc += contribution of band `kind` of level `level` (1..J; the
  // approximation must be of level J). `band.size()` must be M / 2^level and
  // acc.size() must be M; throws fwvr::Error otherwise.
  void add(HalfSpectrum& acc, int level, BandKind kind, const HalfSpectrum& band) const;

  // The M-length tables Phi_j (j = 0..J, Phi_0 = 1) and Psi_j (j = 1..J).
  const std::vector<cfloat>& phi(int level) const;
  const std::vector<cfloat>& psi(int level) const;

 private:
  int size_ = 0;
  int levels_ = 0;
  std::vector<std::vector<cfloat>> phi_;  // phi_[j], j = 0..J (phi_[0] = 1)
  std::vector<std::vector<cfloat>> psi_;  // psi_[j], j = 1..J (psi_[0] unused)
};

}  // namespace fwvr
