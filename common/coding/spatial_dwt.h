#pragma once
// The spatial DWT of the level-J approximation, for coding only
// (docs/coding.md, "Low rates"): K more levels of a 2-D periodic CDF 9/7 DWT
// of A_J's spatial coefficients, so that the coded stream starts from an
// L_J / 2^K square (8 x 8 at M = 256, J = 3, K = 2) as JPEG 2000 starts from
// its fifth level. The server applies it after the c2r of A_J, the client
// undoes it before its r2c; the method's FWD and FWR in the Fourier domain
// are untouched.
//
// 1-D step on x of even length n, s_i = x_{2i}, d_i = x_{2i+1}, indices
// mod n/2 (periodic), the lifting factorisation of CDF 9/7:
//   d_i += a (s_i + s_{i+1}),  s_i += b (d_{i-1} + d_i),
//   d_i += g (s_i + s_{i+1}),  s_i += e (d_{i-1} + d_i),
//   s_i *= z,  d_i /= z,
// a = -1.586134342, b = -0.05298011854, g = 0.8829110762, e = 0.4435068522,
// z = 1.149604398 (a constant x maps to s = sqrt(2) x: orthonormal scaling,
// so a band's synthesis energy per unit is close to 1; spatial_band_energy
// gives it exactly). Output: s in x[0, n/2), d in x[n/2, n). The inverse runs
// the steps backwards with the signs flipped, so forward then inverse is
// exact up to rounding (computed in double, stored in float).
//
// 2-D level on the top-left n x n of an L x L row-major array: every row,
// then every column (the inverse: columns, then rows). Mallat layout: after
// level l (n = L >> (l - 1), h = n / 2), rows [0, h) x cols [0, h) hold the
// low band, cols [h, n) of rows [0, h) the band high along a row (the column
// index c: BandKind D1, as the Fourier bands' D1 is high-pass along u),
// rows [h, n) of cols [0, h) high along a column (D2), the rest both (D3).

#include <cstdint>
#include <vector>

#include "common/wavelet_bands.h"

namespace fwvr::coding {

// In place on the L x L row-major array a; L divisible by 2^levels, L >> levels >= 1.
void spatial_dwt_forward(float* a, int L, int levels);
void spatial_dwt_inverse(float* a, int L, int levels);

// Band (level l in 1..levels; kind; the approximation only at l = levels) of
// the Mallat layout of an L x L array: its first row and column and side L >> l.
struct SpatialBandRect {
  int row = 0, col = 0, size = 0;
};
SpatialBandRect spatial_band_rect(int L, int level, BandKind kind);

// Energy of the inverse transform (all `levels`) of a unit coefficient of
// band (level, kind): sum over the L x L result of its square (the same
// for every position, the transform being periodic). Products of the 1-D
// energies of the low and high synthesis functions.
double spatial_band_energy(int L, int levels, int level, BandKind kind);

}  // namespace fwvr::coding
