#pragma once
// Biorthogonal wavelet filter banks, as DFT tables on the finest level.
//
// Filters: synthesis low/high-pass h, g, analysis (dual) h~, g~, normalised so
// that sum h = sum h~ = sqrt(2). On a length-M array the DFT of a filter is
//   H_M[k] = sum_n h[n] exp(-2 pi i k n / M)   (taps at negative n wrap),
// and at level j (length L_j = M / 2^j) H_{L_j}[k] = H_M[2^j k]. Perfect
// reconstruction per axis, for every k (k' = k + L/2):
//   conj(H~[k]) H[k] + conj(G~[k]) G[k] = 2,
//   conj(H~[k']) H[k] + conj(G~[k']) G[k] = 0.
//
// Wavelets (names for parse_wavelet):
//   haar     h = (1, 1)/sqrt2, g = (1, -1)/sqrt2, orthogonal. Support 2.
//   spline2  Chui's semi-orthogonal linear-spline wavelet (the paper's
//            second-order B-spline wavelet): synthesis h from p = (1, 2, 1)/2,
//            g from q = (1, -6, 10, -6, 1)/12 (normalisation and centring
//            in the .cpp, proved by the PR test); the duals are infinite and are
//            computed exactly in the Fourier domain from the PR conditions. The
//            paper truncates them to 41 taps; support() reports 41.
//   cdf97    Cohen-Daubechies-Feauveau 9/7 (JPEG 2000 irreversible), analysis
//            low-pass 9 taps, synthesis low-pass 7 taps. Support 9.

#include <string>
#include <vector>

#include "common/fft.h"

namespace fwvr {

enum class Wavelet { kHaar, kSpline2, kCdf97 };

Wavelet parse_wavelet(const std::string& name);  // throws fwvr::Error listing names
std::string wavelet_name(Wavelet wavelet);
std::vector<std::string> wavelet_names();

// Longest filter of the bank in taps (for the infinite spline duals, the
// paper's 41-tap truncation).
int filter_support(Wavelet wavelet);

// Deepest J allowed for an M x M slice: every level filtered must be at least
// as long as the filter support, L_{J-1} = M / 2^(J-1) >= support, and L_J even.
int max_levels(Wavelet wavelet, int size);
// Throws fwvr::Error with a clear message when J < 0 or J > max_levels.
void check_levels(Wavelet wavelet, int size, int levels);

// DFT tables at the finest level M.
struct FilterBank {
  Wavelet wavelet = Wavelet::kHaar;
  int size = 0;                      // M
  std::vector<cfloat> h, g;          // synthesis H_M[k], G_M[k], k in [0, M)
  std::vector<cfloat> h_dual, g_dual;  // analysis H~_M[k], G~_M[k]
};

FilterBank make_filter_bank(Wavelet wavelet, int size);

// Time-domain taps: tap i of a filter sits at offset n = first + i.
struct Filter1D {
  int first = 0;
  std::vector<double> taps;
};
struct FilterTaps {
  Filter1D h, g, h_dual, g_dual;
};
// The bank's taps; spline2's infinite duals are computed exactly on a long
// DFT and truncated, centred, to `dual_taps` coefficients (the paper: 41).
FilterTaps filter_taps(Wavelet wavelet, int dual_taps = 41);

}  // namespace fwvr
