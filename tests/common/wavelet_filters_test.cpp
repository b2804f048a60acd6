#include <catch2/catch.hpp>

#include <cmath>
#include <complex>
#include <cstdio>
#include <numbers>
#include <vector>

#include "common/error.h"
#include "common/wavelet_filters.h"

using namespace fwvr;
using cdouble = std::complex<double>;

namespace {

const std::vector<Wavelet> kAll = {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97};

// Largest violation of the two PR conditions over k in [0, M), k' = k + M/2:
//   conj(H~[k]) H[k] + conj(G~[k]) G[k] - 2  and  conj(H~[k']) H[k] + conj(G~[k']) G[k].
template <class C>
double pr_defect(const std::vector<C>& h, const std::vector<C>& g, const std::vector<C>& hd,
                 const std::vector<C>& gd) {
  const int M = static_cast<int>(h.size());
  double worst = 0;
  for (int k = 0; k < M; ++k) {
    const int kp = (k + M / 2) % M;
    const cdouble hk(h[k]), gk(g[k]), hdk(hd[k]), gdk(gd[k]), hdp(hd[kp]), gdp(gd[kp]);
    worst = std::max(worst, std::abs(std::conj(hdk) * hk + std::conj(gdk) * gk - 2.0));
    worst = std::max(worst, std::abs(std::conj(hdp) * hk + std::conj(gdp) * gk));
  }
  return worst;
}

double tap_sum(const Filter1D& f) {
  double s = 0;
  for (double t : f.taps) s += t;
  return s;
}

double tap_at(const Filter1D& f, int n) {
  const int i = n - f.first;
  return (i >= 0 && i < static_cast<int>(f.taps.size())) ? f.taps[i] : 0.0;
}

// Direct DTFT of taps at angle t (independent of filter_dft's index wrapping).
cdouble dtft(const Filter1D& f, double t) {
  cdouble s = 0;
  for (size_t i = 0; i < f.taps.size(); ++i) s += f.taps[i] * std::polar(1.0, -t * (f.first + static_cast<int>(i)));
  return s;
}

// Level-J approximation P_J of a unit impulse at p on a periodic array of
// length n, by direct convolution with the time-domain taps (docs/method.md
// section 2 with real taps): analysis c_{j+1}[k] = sum_i h~[i] c_j[2k + i],
// synthesis c_j[m] = sum_k h[m - 2k] c_{j+1}[k].
std::vector<double> point_response(const FilterTaps& t, int levels, int p, int n) {
  const auto wrap = [](int i, int len) { return ((i % len) + len) % len; };
  std::vector<double> c(n, 0.0);
  c[p] = 1;
  for (int j = 0; j < levels; ++j) {
    const int len = static_cast<int>(c.size());
    std::vector<double> next(len / 2, 0.0);
    for (int k = 0; k < len / 2; ++k)
      for (size_t i = 0; i < t.h_dual.taps.size(); ++i)
        next[k] += t.h_dual.taps[i] * c[wrap(2 * k + t.h_dual.first + static_cast<int>(i), len)];
    c.swap(next);
  }
  for (int j = 0; j < levels; ++j) {
    const int len = static_cast<int>(c.size());
    std::vector<double> up(2 * len, 0.0);
    for (int k = 0; k < len; ++k)
      for (size_t i = 0; i < t.h.taps.size(); ++i)
        up[wrap(2 * k + t.h.first + static_cast<int>(i), 2 * len)] += t.h.taps[i] * c[k];
    c.swap(up);
  }
  return c;
}

// Smallest R with sum over |m - p| > R (periodic) of r[m]^2 <= eps * sum r^2.
int energy_radius(const std::vector<double>& r, int p, double eps) {
  const int n = static_cast<int>(r.size());
  double total = 0;
  for (double x : r) total += x * x;
  double outside = total;
  for (int radius = 0; radius < n / 2; ++radius) {
    const double lo = r[((p - radius) % n + n) % n], hi = r[(p + radius) % n];
    outside -= lo * lo;
    if (radius > 0) outside -= hi * hi;
    if (outside <= eps * total) return radius;
  }
  return n / 2;
}

}  // namespace

TEST_CASE("PR conditions hold at every frequency for every wavelet", "[wavelet]") {
  for (Wavelet w : kAll)
    for (int M : {8, 64, 96, 256, 1024}) {
      INFO(wavelet_name(w) << " M = " << M);
      const FilterTables t = make_filter_tables(w, M);
      // Double tables: each term is a product of values of magnitude <= 2 from
      // sums of <= 9 taps, so rounding is a few 1e-16; 1e-13 leaves 100x room.
      const double d = pr_defect(t.h, t.g, t.h_dual, t.g_dual);
      CHECK(d < 1e-13);
      // Float tables: each entry rounded to 2^-24 relative, |entries| <= 2:
      // four products of two rounded values, <= 8 * 2 * 2 * 6e-8 ~ 2e-6.
      const FilterBank b = make_filter_bank(w, M);
      CHECK(pr_defect(b.h, b.g, b.h_dual, b.g_dual) < 2e-6);
      if (M == 1024) std::printf("[measured] %s PR defect (double tables, M=1024): %.3g\n", wavelet_name(w).c_str(), d);
    }
}

TEST_CASE("Filter normalisation: sum h = sum h~ = sqrt2, sum g = sum g~ = 0", "[wavelet]") {
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kCdf97}) {
    INFO(wavelet_name(w));
    const FilterTaps t = filter_taps(w);
    // Sums of <= 9 doubles: rounding ~1e-16.
    CHECK(tap_sum(t.h) == Approx(std::numbers::sqrt2).margin(1e-14));
    CHECK(tap_sum(t.h_dual) == Approx(std::numbers::sqrt2).margin(1e-14));
    CHECK(std::abs(tap_sum(t.g)) < 1e-14);
    CHECK(std::abs(tap_sum(t.g_dual)) < 1e-14);
  }
  // Spline2: synthesis taps exactly; the infinite duals through their DFT at
  // k = 0 (H~[0] = sum h~), which is exact, and their 201-tap truncation
  // (tail beyond +-100 below 0.52^100 ~ 1e-29).
  const FilterTaps s = filter_taps(Wavelet::kSpline2, 201);
  CHECK(tap_sum(s.h) == Approx(std::numbers::sqrt2).margin(1e-14));
  CHECK(std::abs(tap_sum(s.g)) < 1e-14);
  CHECK(tap_sum(s.h_dual) == Approx(std::numbers::sqrt2).margin(1e-12));
  CHECK(std::abs(tap_sum(s.g_dual)) < 1e-12);
  const FilterTables t = make_filter_tables(Wavelet::kSpline2, 64);
  CHECK(std::abs(t.h_dual[0] - std::numbers::sqrt2) < 1e-14);
  CHECK(std::abs(t.g_dual[0]) < 1e-14);
  CHECK(std::abs(t.h[0] - std::numbers::sqrt2) < 1e-14);
}

TEST_CASE("Haar taps and tap counts", "[wavelet]") {
  const double s = 1 / std::numbers::sqrt2;
  const FilterTaps h = filter_taps(Wavelet::kHaar);
  CHECK(h.h.first == 0);
  CHECK(h.h.taps == std::vector<double>{s, s});
  CHECK(h.g.taps == std::vector<double>{s, -s});
  CHECK(h.h_dual.taps == h.h.taps);
  CHECK(h.g_dual.taps == h.g.taps);
  const FilterTaps c = filter_taps(Wavelet::kCdf97);
  CHECK(c.h_dual.taps.size() == 9);
  CHECK(c.h.taps.size() == 7);
  CHECK(c.g.taps.size() == 9);
  CHECK(c.g_dual.taps.size() == 7);
  const FilterTaps p = filter_taps(Wavelet::kSpline2);
  CHECK(p.h.taps.size() == 3);
  CHECK(p.g.taps.size() == 5);
  CHECK(p.h_dual.taps.size() == 41);
  CHECK(p.h_dual.first == -20);
  CHECK(p.g_dual.first == -19);  // centred on g~'s symmetry centre n = 1
  CHECK_THROWS_AS(filter_taps(Wavelet::kSpline2, 40), Error);
}

TEST_CASE("CDF 9/7 taps equal the published JPEG 2000 values", "[wavelet]") {
  // JPEG 2000 Part 1 (ISO 15444-1, table F.4) gives the irreversible 9/7
  // filters to 12 digits, normalised to sum 1 (analysis low-pass) and 2
  // (synthesis low-pass); times sqrt2/1 and sqrt2/2 they are the sqrt2-normalised
  // ones. Tolerance: the published rounding, 5e-13 * sqrt2 < 1e-12.
  const double a[5] = {0.602949018236, 0.266864118443, -0.078223266529, -0.016864118443, 0.026748757411};
  const double s[4] = {1.115087052457, 0.591271763114, -0.057543526229, -0.091271763114};
  const FilterTaps t = filter_taps(Wavelet::kCdf97);
  const double r2 = std::numbers::sqrt2;
  for (int n = 0; n <= 4; ++n) {
    CHECK(tap_at(t.h_dual, n) == Approx(a[n] * r2).margin(1e-12));
    CHECK(tap_at(t.h_dual, -n) == Approx(a[n] * r2).margin(1e-12));
  }
  for (int n = 0; n <= 3; ++n) {
    CHECK(tap_at(t.h, n) == Approx(s[n] * r2 / 2).margin(1e-12));
    CHECK(tap_at(t.h, -n) == Approx(s[n] * r2 / 2).margin(1e-12));
  }
  // Alternating flip, g[n] = (-1)^n h~[1 - n], g~[n] = (-1)^n h[1 - n].
  for (int n = -6; n <= 6; ++n) {
    const double sign = (n & 1) ? -1.0 : 1.0;
    CHECK(tap_at(t.g, n) == sign * tap_at(t.h_dual, 1 - n));
    CHECK(tap_at(t.g_dual, n) == sign * tap_at(t.h, 1 - n));
  }
}

TEST_CASE("Duals from the modulation system agree with the tabulated and closed forms", "[wavelet]") {
  // For every wavelet, solving the two PR conditions for the duals from H, G,
  //   det = H[k] G[k'] - G[k] H[k'],  conj(H~) = 2 G[k'] / det,  conj(G~) = -2 H[k'] / det,
  // must give the tables (for haar/cdf97 these come from the taps, an
  // independent route). |det| is measured on a dense grid and must stay away
  // from 0. Tolerance 1e-13: double rounding of O(1) quantities over |det| >= 0.5.
  const int M = 2048;
  for (Wavelet w : kAll) {
    INFO(wavelet_name(w));
    const FilterTables t = make_filter_tables(w, M);
    double min_det = 1e300, worst = 0;
    for (int k = 0; k < M; ++k) {
      const int kp = (k + M / 2) % M;
      const cdouble det = t.h[k] * t.g[kp] - t.g[k] * t.h[kp];
      min_det = std::min(min_det, std::abs(det));
      worst = std::max(worst, std::abs(std::conj(2.0 * t.g[kp] / det) - t.h_dual[k]));
      worst = std::max(worst, std::abs(std::conj(-2.0 * t.h[kp] / det) - t.g_dual[k]));
    }
    std::printf("[measured] %s: min |det| = %.6f, modulation-system dual vs table: %.3g\n",
                wavelet_name(w).c_str(), min_det, worst);
    CHECK(min_det > 0.4);
    CHECK(worst < 1e-13);
  }
  // Spline2 closed form: H~(t) = H(t) E(t) / E(2t), E(t) = (2 + cos t)/3 the
  // Euler-Frobenius polynomial of N_4 (autocorrelation of the hat function).
  const FilterTables t = make_filter_tables(Wavelet::kSpline2, M);
  double worst = 0;
  for (int k = 0; k < M; ++k) {
    const double th = 2 * std::numbers::pi * k / M;
    const cdouble expected = t.h[k] * ((2 + std::cos(th)) / 3) / ((2 + std::cos(2 * th)) / 3);
    worst = std::max(worst, std::abs(expected - t.h_dual[k]));
  }
  CHECK(worst < 1e-13);
  // An even shift of g (taps at n = 0..4 instead of -1..3) makes det vanish at
  // k = M/4, which is why g is centred at n = 1.
  Filter1D g_even{0, filter_taps(Wavelet::kSpline2).g.taps};
  const Filter1D h = filter_taps(Wavelet::kSpline2).h;
  const double q = std::numbers::pi / 2;
  const cdouble det_even = dtft(h, q) * dtft(g_even, q + std::numbers::pi) - dtft(g_even, q) * dtft(h, q + std::numbers::pi);
  CHECK(std::abs(det_even) < 1e-15);
}

TEST_CASE("Spline2 duals decay, the 41-tap truncation's PR defect is small and measured", "[wavelet]") {
  const FilterTaps full = filter_taps(Wavelet::kSpline2, 401);
  // Symmetry: h~ about 0, g~ about 1 (rounding of a 4096-point inverse DFT, ~1e-16).
  for (int n = 0; n <= 50; ++n) {
    CHECK(std::abs(tap_at(full.h_dual, n) - tap_at(full.h_dual, -n)) < 1e-14);
    CHECK(std::abs(tap_at(full.g_dual, 1 + n) - tap_at(full.g_dual, 1 - n)) < 1e-14);
  }
  // Geometric decay: the poles of E(t)/E(2t) sit at w^2 = -2 +- sqrt3, so
  // |tap n| ~ C (2 - sqrt3)^(|n|/2) = C 0.5176^|n|. Measured tail beyond +-20
  // (the part the 41-tap truncation drops) and the ratio of successive
  // envelope values.
  double tail_h = 0, tail_g = 0;
  for (int n = 21; n <= 200; ++n) {
    tail_h = std::max({tail_h, std::abs(tap_at(full.h_dual, n)), std::abs(tap_at(full.h_dual, -n))});
    tail_g = std::max({tail_g, std::abs(tap_at(full.g_dual, 1 + n)), std::abs(tap_at(full.g_dual, 1 - n))});
  }
  std::printf("[measured] spline2 dual taps: h~[0] = %.12f, max |h~[n]| for |n| > 20: %.3g, max |g~[1+n]| for |n| > 20: %.3g\n",
              tap_at(full.h_dual, 0), tail_h, tail_g);
  // Bound: measured 8.55e-7 for both (|h~[21]| = |g~[22]|), i.e. ~5 * 0.5176^21.
  CHECK(tail_h < 1e-6);
  CHECK(tail_g < 1e-6);
  CHECK(tail_h > 1e-8);  // the duals really are infinite: the truncation drops something
  const double rate = std::sqrt(2 - std::sqrt(3.0));
  // Beyond the support of H E (|n| <= 2) the taps obey E(2t)'s recurrence
  // h~[n+2] + 4 h~[n] + h~[n-2] = 0 with only the decaying root, so
  // h~[n+2] / h~[n] = -(2 - sqrt3) exactly; checked while the taps (>= 1e-9 at
  // n = 28) are far above their double rounding (~1e-17), hence 1e-6.
  for (int n = 4; n <= 28; ++n) {
    const double r = tap_at(full.h_dual, n + 2) / tap_at(full.h_dual, n);
    CHECK(r == Approx(-rate * rate).epsilon(1e-6));
  }

  // PR defect of the paper's 41-tap truncated duals, at M = 256.
  const FilterTaps t41 = filter_taps(Wavelet::kSpline2, 41);
  const int M = 256;
  const auto h = filter_dft(t41.h, M), g = filter_dft(t41.g, M);
  const auto hd = filter_dft(t41.h_dual, M), gd = filter_dft(t41.g_dual, M);
  const double defect = pr_defect(h, g, hd, gd);
  const FilterTables exact = make_filter_tables(Wavelet::kSpline2, M);
  double table_err = 0;
  for (int k = 0; k < M; ++k)
    table_err = std::max({table_err, std::abs(hd[k] - exact.h_dual[k]), std::abs(gd[k] - exact.g_dual[k])});
  std::printf("[measured] spline2 41-tap truncation: PR defect %.3g, max |dual DFT error| %.3g (M = 256)\n", defect,
              table_err);
  CHECK(defect < 1e-5);
  CHECK(defect > 1e-9);  // measured ~1e-6: the exact tables (defect < 1e-13) are the better choice
  // A 401-tap truncation's DFT equals the exact tables to double rounding.
  const auto hd401 = filter_dft(full.h_dual, M);
  for (int k = 0; k < M; ++k) CHECK(std::abs(hd401[k] - exact.h_dual[k]) < 1e-13);
}

TEST_CASE("Approximation reach: the table equals brute-force convolution", "[wavelet]") {
  // Brute force of the definition in wavelet_filters.h for J = 1..7: the
  // spline2 duals truncated to 201 taps (0.518^100: far below the 1e-6
  // energy tolerance), an array of 48 2^J samples (the response spans at
  // most ~11 2^J), every position of one block.
  for (Wavelet w : {Wavelet::kSpline2, Wavelet::kCdf97}) {
    const FilterTaps taps = filter_taps(w, 201);
    double last_ratio = 0;
    for (int J = 1; J <= 7; ++J) {
      const int n = 48 << J;
      int reach = 0;
      for (int p = n / 2; p < n / 2 + (1 << J); ++p)
        reach = std::max(reach, energy_radius(point_response(taps, J, p, n), p, 1e-6));
      INFO(wavelet_name(w) << " J = " << J);
      CHECK(approximation_reach(w, J) == reach);
      last_ratio = static_cast<double>(reach) / (1 << J);
    }
    // Deeper levels: the bound (R_7 + 1) 2^(J-7) stays above the growth rate.
    CHECK(approximation_reach(w, 8) >= last_ratio * 256);
    CHECK(approximation_reach(w, 9) == 2 * approximation_reach(w, 8));
  }
  // Haar: P_J averages the aligned 2^J block, nothing leaves it.
  const FilterTaps haar = filter_taps(Wavelet::kHaar);
  const std::vector<double> r = point_response(haar, 3, 16 + 5, 64);
  for (int m = 0; m < 64; ++m) CHECK(std::abs(r[m] - (m >= 16 && m < 24 ? 1.0 / 8 : 0.0)) < 1e-15);
  CHECK(approximation_reach(Wavelet::kHaar, 5) == 0);
  // spline2's reach is only ~1.3x cdf97's despite 41 against 9 taps.
  CHECK(approximation_reach(Wavelet::kSpline2, 5) < 1.35 * approximation_reach(Wavelet::kCdf97, 5));
  CHECK_THROWS_AS(approximation_reach(Wavelet::kCdf97, 0), Error);
}

TEST_CASE("Level rule: max_levels and check_levels", "[wavelet]") {
  CHECK(max_levels(Wavelet::kSpline2, 256) == 3);  // the paper's "at most three levels": 4 R_4 = 664 > 256
  CHECK(max_levels(Wavelet::kHaar, 256) == 7);     // L_7 = 2
  CHECK(max_levels(Wavelet::kCdf97, 256) == 3);    // 4 R_3 = 128 <= 256 < 4 R_4 = 260
  CHECK(max_levels(Wavelet::kCdf97, 64) == 2);     // 4 R_2 = 64
  CHECK(max_levels(Wavelet::kSpline2, 64) == 1);   // 4 R_1 = 44 <= 64 < 4 R_2 = 88
  CHECK(max_levels(Wavelet::kSpline2, 32) == 0);
  CHECK(max_levels(Wavelet::kHaar, 96) == 4);      // 96 = 2^5 * 3: L_4 = 6 even, L_5 = 3 odd
  // Brute force of the rule for every even M up to 2048.
  for (Wavelet w : kAll)
    for (int M = 2; M <= 2048; M += 2) {
      int expected = 0;
      for (int J = 1; J < 20; ++J) {
        const bool even_int = M % (1 << J) == 0 && (M >> J) % 2 == 0;
        if (!even_int || 4 * approximation_reach(w, J) > M) break;
        expected = J;
      }
      INFO(wavelet_name(w) << " M = " << M);
      CHECK(max_levels(w, M) == expected);
      CHECK_NOTHROW(check_levels(w, M, expected));
      CHECK_THROWS_AS(check_levels(w, M, expected + 1), Error);
    }
  using Catch::Matchers::Contains;
  CHECK_THROWS_WITH(check_levels(Wavelet::kSpline2, 256, 4),
                    Contains("spline2") && Contains("256") && Contains("J = 4") && Contains("0..3"));
  CHECK_THROWS_WITH(check_levels(Wavelet::kHaar, 128, -1), Contains("haar") && Contains("J = -1"));
  CHECK_THROWS_AS(max_levels(Wavelet::kHaar, 7), Error);
  CHECK_THROWS_AS(max_levels(Wavelet::kHaar, 0), Error);
  CHECK_THROWS_AS(make_filter_bank(Wavelet::kCdf97, 15), Error);
}

TEST_CASE("Wavelet names round-trip", "[wavelet]") {
  for (const std::string& n : wavelet_names()) CHECK(wavelet_name(parse_wavelet(n)) == n);
  CHECK_THROWS_WITH(parse_wavelet("db4"), Catch::Matchers::Contains("haar"));
}

TEST_CASE("shared_filter_bank builds each bank once and equals make_filter_bank", "[filters]") {
  // The per-view paths take their tables from this cache: the same object
  // comes back for the same key, and its tables are make_filter_bank's.
  const auto a = shared_filter_bank(Wavelet::kSpline2, 64), b = shared_filter_bank(Wavelet::kSpline2, 64);
  CHECK(a.get() == b.get());
  CHECK(shared_filter_bank(Wavelet::kSpline2, 128).get() != a.get());
  const FilterBank direct = make_filter_bank(Wavelet::kSpline2, 64);
  CHECK(a->h_dual == direct.h_dual);
  CHECK(a->g == direct.g);
  CHECK_THROWS_AS(shared_filter_bank(Wavelet::kHaar, 15), Error);
}
