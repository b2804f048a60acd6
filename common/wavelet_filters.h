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
// Analysis is a correlation followed by keeping the even samples,
//   a_{j+1}[n] = sum_m h~[m] a_j[2n + m]   (periodic in the array length),
// synthesis an upsampling (zeros between samples) followed by convolution with h.
// All high-pass filters follow from the low-pass ones by the alternating flip
//   g[n] = (-1)^n h~[1 - n],  g~[n] = (-1)^n h[1 - n]
// (haar, cdf97), which makes the second PR condition hold identically and
// reduces the first to P(k) + P(k + L/2) = 2 with P = conj(H~) H.
//
// Wavelets (names for parse_wavelet):
//   haar     h = (1, 1)/sqrt2 at n = 0, 1; g = (1, -1)/sqrt2 at n = 0, 1;
//            orthogonal (h~ = h, g~ = g). Support 2.
//   spline2  Chui's semi-orthogonal linear-spline wavelet (the paper's
//            second-order B-spline wavelet): h = (1, 2, 1)/(2 sqrt2) at
//            n = -1..1 (p / sqrt2), g = (1, -6, 10, -6, 1)/(12 sqrt2) at
//            n = -1..3 (q / sqrt2, centred at n = 1: the odd shift against h
//            without which det below vanishes at k = M/4). The duals are
//            infinite; the tables hold them EXACTLY per frequency, from the
//            2 x 2 modulation system of the two PR conditions:
//              det = H[k] G[k'] - G[k] H[k'],
//              conj(H~[k]) = 2 G[k'] / det,  conj(G~[k]) = -2 H[k'] / det,
//            (|det| >= 2/3 on the unit circle, measured by the tests). This equals the closed form
//            H~(t) = H(t) E(t) / E(2t), E(t) = (2 + cos t)/3 the Euler-Frobenius
//            polynomial of N_4 (checked by the tests). h~ is symmetric about 0
//            (h~[0] = 0.9659258263, h~[1] = 0.4482877361, h~[2] = -0.1640846996),
//            g~ about 1 (g~[1] = 1.2247448714, g~[1+-1] = -0.4482877361); both
//            decay like 0.5176^|n| (= sqrt(2 - sqrt3)), |tap| < 8.6e-7 beyond +-20. The
//            paper truncates them to 41 taps; support() reports 41.
//   cdf97    Cohen-Daubechies-Feauveau 9/7 (JPEG 2000 irreversible), analysis
//            low-pass h~ 9 taps at n = -4..4, synthesis low-pass h 7 taps at
//            n = -3..3, computed in double from the closed form
//              H(t)  = sqrt2 cos^4(t/2) (1 - y / y0),
//              H~(t) = sqrt2 cos^4(t/2) (y^2 + b y + c) / c,   y = sin^2(t/2),
//            where 20 y^3 + 10 y^2 + 4 y + 1 = 20 (y - y0)(y^2 + b y + c) is the
//            Daubechies halfband polynomial of order 4 (y0 its real root), so
//            H~ H = 2 cos^8 Q(y) satisfies P(t) + P(t + pi) = 2 exactly.
//            h~ = (0.0378284555, -0.0238494650, -0.1106244044, 0.3774028556,
//                  0.8526986790, ...symmetric), h = (-0.0645388826,
//                  -0.0406894176, 0.4180922732, 0.7884856164, ...symmetric).
//            g (9 taps, n = -3..5) and g~ (7 taps, n = -2..4) by the flip. Support 9.

#include <complex>
#include <memory>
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

// Deepest J allowed for an M x M slice (the refusal rule: a depth whose last
// filtered level is shorter than the filter support is refused):
//   L_{J-1} = M / 2^(J-1) >= support (for J >= 1), and L_J = M / 2^J an even
//   integer >= 2. J = 0 (no decomposition) needs M even and >= 2.
// Throws fwvr::Error when M itself is not even and >= 2.
int max_levels(Wavelet wavelet, int size);
// Throws fwvr::Error naming wavelet, M, J and the maximum when J < 0 or
// J > max_levels(wavelet, M).
void check_levels(Wavelet wavelet, int size, int levels);

// DFT tables at the finest level M.
struct FilterBank {
  Wavelet wavelet = Wavelet::kHaar;
  int size = 0;                      // M
  std::vector<cfloat> h, g;          // synthesis H_M[k], G_M[k], k in [0, M)
  std::vector<cfloat> h_dual, g_dual;  // analysis H~_M[k], G~_M[k]
};

// M must be even and >= 2 (the dual needs k + M/2).
FilterBank make_filter_bank(Wavelet wavelet, int size);
// The same bank, built once per (wavelet, size) for the whole process and
// shared (thread-safe): the per-view paths use this, so a view never pays
// for the tables.
std::shared_ptr<const FilterBank> shared_filter_bank(Wavelet wavelet, int size);

// The same tables in double precision (make_filter_bank rounds these), for
// tests of the PR conditions to double precision.
struct FilterTables {
  std::vector<std::complex<double>> h, g, h_dual, g_dual;
};
FilterTables make_filter_tables(Wavelet wavelet, int size);

// Time-domain taps: tap i of a filter sits at offset n = first + i.
struct Filter1D {
  int first = 0;
  std::vector<double> taps;
};
struct FilterTaps {
  Filter1D h, g, h_dual, g_dual;
};
// The bank's taps; spline2's infinite duals are computed exactly on a long
// DFT (4096 points; the neglected tail is below 1e-300) and truncated, centred
// on their symmetry centre (0 for h~, 1 for g~), to `dual_taps` coefficients
// (odd, 1..1001; the paper: 41). Haar and cdf97 ignore dual_taps.
FilterTaps filter_taps(Wavelet wavelet, int dual_taps = 41);

// DFT of taps on a length-M array, H_M[k] = sum_n f[n] exp(-2 pi i k n / M),
// in double (taps longer than M wrap).
std::vector<std::complex<double>> filter_dft(const Filter1D& filter, int size);

}  // namespace fwvr
