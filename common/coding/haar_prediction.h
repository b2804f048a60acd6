#pragma once
// Haar detail prediction, for coding only (docs/coding.md, "Haar prediction";
// layout option bit 4, protocol v7): the coded stream of a Haar view carries
// each detail band less a prediction from the approximation of its own level,
// the predict step of the S+P transform (Said & Pearlman 1996) that turns the
// Haar transform into the biorthogonal 2/6 one. Haar's details of a smooth
// picture are its slopes (one vanishing moment); less the prediction they
// are its third differences (three), which the bit-plane coder spends far
// fewer bytes on. The level-J approximation, the method's Haar FWD and FWR
// in the Fourier domain and every band the client adds into its accumulator
// are Haar's: the server applies the prediction after the bands' c2r, the
// client removes it before their r2c.
//
// Conventions (common/wavelet_filters.h, Haar: h = (1, 1)/sqrt2, g~ = (1, -1)/sqrt2
// at n = 0, 1): along an axis s_n = (x_2n + x_2n+1)/sqrt2, d_n = (x_2n - x_2n+1)/sqrt2,
// indices periodic in the band's side L. The prediction of d from s,
//   P(s)_n = (s_n+1 - s_n-1) / 8,
// is exact for x quadratic in n; d' = d + P(s). Bands are L x L row-major
// (row r, column c); D1 is high-pass along c (the Fourier bands' u), D2 along
// r, D3 along both, and A the level's approximation. The 2-D step is the
// separable one (rows' lifting, then columns'):
//   D1' = D1 + P_c(A),  D2' = D2 + P_r(A),  D3' = D3 + P_c(D2) + P_r(D1'),
// and its inverse runs it backwards:
//   D1 = D1' - P_c(A),  D2 = D2' - P_r(A),  D3 = D3' - P_r(D1') - P_c(D2).
// A_j for j < J is the Haar synthesis of level j + 1's (unpredicted) bands:
//   A_j[2r + a][2c + b] = (A + s_b D1 + s_a D2 + s_a s_b D3)[r][c] / 2,
// s_0 = +1, s_1 = -1.

#include <vector>

#include "common/coding/coded_layout.h"

namespace fwvr::coding {

// In place on the level's three detail bands, given its approximation a.
void haar_predict_forward(const float* a, float* d1, float* d2, float* d3, int L);
void haar_predict_inverse(const float* a, float* d1, float* d2, float* d3, int L);

// The 2L x 2L approximation one level finer from a level's four bands.
void haar_synthesis(const float* a, const float* d1, const float* d2, const float* d3, int L, float* finer);

// Synthesis energy of a unit coefficient of each band of `order` (of an
// M x M, J-level decomposition) when the details of levels finest_level..J
// travel predicted (the finer ones are not coded, so not predicted): the
// energy of its picture after the inverse prediction and the Haar synthesis
// of every level (a unit of A_J also moves the details predicted from it).
// The 2-D step is separable, so this is the product of two 1-D energies,
// each computed by synthesising a unit impulse (in double; the same for
// every position, the steps being periodic).
std::vector<double> haar_predicted_gains(int M, int levels, int finest_level, const std::vector<CodedBandInfo>& order);

}  // namespace fwvr::coding
