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
// The wavelet of a view that names none (an empty ViewRequest.wavelet on the
// wire, docs/protocol.md), the one default of the library, the client and the viewer.
inline constexpr Wavelet kDefaultWavelet = Wavelet::kHaar;
// fwvr-render's wavelet for a coded (embedded) stream when --wavelet is not
// given: the one whose stream needs the fewest bytes (docs/results.md).
inline constexpr Wavelet kDefaultCodedWavelet = Wavelet::kCdf97;

Wavelet parse_wavelet(const std::string& name);  // throws fwvr::Error listing names
std::string wavelet_name(Wavelet wavelet);
std::vector<std::string> wavelet_names();

// Longest filter of the bank in taps (for the infinite spline duals, the
// paper's 41-tap truncation).
int filter_support(Wavelet wavelet);

// Reach R_J of the level-J approximation, in finest-level pixels: P_J, the
// projection onto V_J (analysis down to level J, synthesis back to level 0),
// spreads a point at p over [p - R_J, p + R_J] to all but 1e-6 of the
// response's energy (amplitude ~1e-3 of the peak), the worst p over the 2^J
// positions of a block. This, not the nominal tap count, sets how far a
// coarse stage smears an object and so when it wraps round the periodic
// M x M picture: spline2's exact duals decay like 0.518^|n|, so its reach is
// only 1.3x cdf97's (R_J / 2^J -> 5.19 against 4.08). Measured from the
// filters for J = 1..7 (tests/common/wavelet_filters_test.cpp recomputes
// them by brute-force convolution); deeper levels use (R_7 + 1) 2^(J-7),
// above the measured growth. Haar returns 0: its projector averages each
// aligned 2^J block, and the blocks tile the period, so it never wraps.
int approximation_reach(Wavelet wavelet, int levels);

// Deepest J allowed for an M x M slice. The refusal rule: L_J = M / 2^J must
// be an even integer >= 2 and, for the filters that overlap blocks,
//   4 R_J <= M,
// i.e. the level-J point response spans at most half the picture. Measured
// on the head phantom at M = 256 (bench/stability_bench, docs/results.md
// "Too many levels"): the coarse stage's wrap error steps from 1.4e-3 to
// 1.1e-2 between J = 3 and 4 for both spline2 and cdf97, and the rule puts
// both limits at J = 3 (the paper's "at most three levels"); an object of
// half the size stays below 3e-5 one level deeper, so the rule is
// conservative there. J = 0 (no decomposition) needs M even and >= 2.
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
