#pragma once
// Detail prediction, for coding only (docs/coding.md, "Detail prediction";
// layout option bit 4): the coded stream of a Haar view (protocol v7) or a
// spline2 view (v8) carries each detail band less a prediction from the
// approximation of its own level, a lifting predict step on top of the
// wavelet. The level-J approximation, the method's FWD and FWR in the
// Fourier domain and every band the client adds into its accumulator are
// the wavelet's own: the server applies the prediction after the bands' c2r,
// the client removes it before their r2c.
//
// Conventions (common/wavelet_filters.h): along an axis the analysis is
// s_n = sum_m h~_m x_2n+m, d_n = sum_m g~_m x_2n+m and the synthesis
// x_n = sum_k h_n-2k s_k + g_n-2k d_k, indices periodic in the band's side
// L. The prediction of d from s is a filter p on s,
//   P(s)_n = sum_i p_i s_n+i,   d' = d + P(s),
//   haar:    p_-1..1 = (-1, 0, 1) / 8: P(s)_n = (s_n+1 - s_n-1) / 8, the S+P
//            transform's predict step (Said & Pearlman 1996), which turns
//            Haar into the biorthogonal 2/6 transform: d' vanishes for x
//            quadratic in n (Haar's d for x linear only);
//   spline2: p_-2..3 = (b, a, -a - b, -a - b, a, b), a = 15/256, b = -7/768:
//            P(s) = a f1 + b f2 with f1_n = s_n+2 - s_n+1 - s_n + s_n-1,
//            f2_n = s_n+3 - s_n+1 - s_n + s_n-2; (a, b) cancel the 2nd and
//            4th moments of g~ (about its centre n = 1) in the filter d'
//            applies to x, the odd ones vanishing by symmetry, so that d'
//            vanishes for x of degree <= 5 (spline2's d for degree <= 1).
// Bands are L x L row-major (row r, column c); D1 is high-pass along c (the
// Fourier bands' u), D2 along r, D3 along both, and A the level's
// approximation. The 2-D step is the separable one (rows' lifting, then
// columns'):
//   D1' = D1 + P_c(A),  D2' = D2 + P_r(A),  D3' = D3 + P_c(D2) + P_r(D1'),
// and its inverse runs it backwards:
//   D1 = D1' - P_c(A),  D2 = D2' - P_r(A),  D3 = D3' - P_r(D1') - P_c(D2).
// A_j for j < J is the wavelet's synthesis of level j + 1's (unpredicted)
// bands, separable: along c, then along r.

#include <vector>

#include "common/coding/coded_layout.h"
#include "common/wavelet_filters.h"

namespace fwvr::coding {

// Haar and spline2 have a predictor; cdf97 (four lifting steps already,
// four vanishing moments) has none.
bool has_detail_prediction(Wavelet wavelet);

// In place on the level's three detail bands, given its approximation a.
void predict_forward(Wavelet wavelet, const float* a, float* d1, float* d2, float* d3, int L);
void predict_inverse(Wavelet wavelet, const float* a, float* d1, float* d2, float* d3, int L);

// The 2L x 2L approximation one level finer from a level's four bands.
void wavelet_synthesis(Wavelet wavelet, const float* a, const float* d1, const float* d2, const float* d3, int L,
                       float* finer);

// Synthesis energy of a unit coefficient of each band of `order` (of an
// M x M, J-level decomposition) when the details of levels finest_level..J
// travel predicted (the finer ones are not coded, so not predicted): the
// energy of its picture after the inverse prediction and the synthesis of
// every level (a unit of A_J also moves the details predicted from it). The
// 2-D step is separable, so this is the product of two 1-D energies, each
// computed by synthesising a unit impulse (in double; the same for every
// position, the steps being periodic).
std::vector<double> predicted_gains(Wavelet wavelet, int M, int levels, int finest_level,
                                    const std::vector<CodedBandInfo>& order);

}  // namespace fwvr::coding
