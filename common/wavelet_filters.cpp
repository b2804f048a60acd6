#include "common/wavelet_filters.h"

#include <cmath>
#include <cstdint>
#include <map>
#include <mutex>
#include <numbers>
#include <utility>

#include "common/error.h"

namespace fwvr {
namespace {

using cdouble = std::complex<double>;
constexpr double kPi = std::numbers::pi;
constexpr double kSqrt2 = std::numbers::sqrt2;
constexpr int kLongDft = 4096;  // spline2 dual taps: aliasing ~0.5176^2048, nil

// Laurent polynomial in w = exp(-i t): coefficient c[i] of w^(first + i).
struct Laurent {
  int first = 0;
  std::vector<double> c;
};

Laurent operator*(const Laurent& a, const Laurent& b) {
  Laurent r{a.first + b.first, std::vector<double>(a.c.size() + b.c.size() - 1, 0.0)};
  for (size_t i = 0; i < a.c.size(); ++i)
    for (size_t j = 0; j < b.c.size(); ++j) r.c[i + j] += a.c[i] * b.c[j];
  return r;
}

Laurent scaled(Laurent a, double s) {
  for (double& x : a.c) x *= s;
  return a;
}

Laurent operator+(const Laurent& a, const Laurent& b) {
  const int first = std::min(a.first, b.first);
  const int last = std::max(a.first + static_cast<int>(a.c.size()), b.first + static_cast<int>(b.c.size()));
  Laurent r{first, std::vector<double>(last - first, 0.0)};
  for (size_t i = 0; i < a.c.size(); ++i) r.c[a.first - first + i] += a.c[i];
  for (size_t i = 0; i < b.c.size(); ++i) r.c[b.first - first + i] += b.c[i];
  return r;
}

Filter1D to_filter(const Laurent& p) { return Filter1D{p.first, p.c}; }

// g[n] = (-1)^n f[1 - n].
Filter1D alternating_flip(const Filter1D& f) {
  const int n_taps = static_cast<int>(f.taps.size());
  const int last = f.first + n_taps - 1;
  Filter1D g{1 - last, std::vector<double>(n_taps)};
  for (int i = 0; i < n_taps; ++i) {
    const int n = g.first + i;
    g.taps[i] = ((n & 1) ? -1.0 : 1.0) * f.taps[1 - n - f.first];
  }
  return g;
}

FilterTaps haar_taps() {
  const double s = 1.0 / kSqrt2;
  return FilterTaps{{0, {s, s}}, {0, {s, -s}}, {0, {s, s}}, {0, {s, -s}}};
}

// CDF 9/7 from the factorised Daubechies halfband polynomial (see header).
FilterTaps cdf97_taps() {
  // Real root of 20 y^3 + 10 y^2 + 4 y + 1 (the only one; the cubic is
  // increasing, derivative 60 y^2 + 20 y + 4 > 0). Newton to convergence.
  double y0 = -0.34;
  for (int it = 0; it < 60; ++it) {
    const double f = ((20 * y0 + 10) * y0 + 4) * y0 + 1;
    const double df = (60 * y0 + 20) * y0 + 4;
    y0 -= f / df;
  }
  const double b = 0.5 + y0;    // y^2 coefficient: b - y0 = 1/2
  const double c = 0.2 + b * y0;  // y coefficient: c - b y0 = 1/5
  const Laurent y{-1, {-0.25, 0.5, -0.25}};    // sin^2(t/2) = (2 - w - 1/w)/4
  const Laurent cos2{-1, {0.25, 0.5, 0.25}};   // cos^2(t/2)
  const Laurent one{0, {1.0}};
  const Laurent cos4 = cos2 * cos2;
  const Laurent synth = scaled(cos4 * (one + scaled(y, -1.0 / y0)), kSqrt2);
  const Laurent analysis = scaled(cos4 * (y * y + scaled(y, b) + scaled(one, c)), kSqrt2 / c);
  FilterTaps t;
  t.h = to_filter(synth);           // 7 taps, n = -3..3
  t.h_dual = to_filter(analysis);   // 9 taps, n = -4..4
  t.g = alternating_flip(t.h_dual);  // 9 taps, n = -3..5
  t.g_dual = alternating_flip(t.h);  // 7 taps, n = -2..4
  return t;
}

// Spline2 synthesis filters (header): p / sqrt2 centred at 0, q / sqrt2 centred at 1.
Filter1D spline2_h() { return {-1, {0.5 / kSqrt2, 1.0 / kSqrt2, 0.5 / kSqrt2}}; }
Filter1D spline2_g() {
  const double s = 1.0 / (12.0 * kSqrt2);
  return {-1, {s, -6 * s, 10 * s, -6 * s, s}};
}

// sum_n f[n] exp(-i t n) and sum_n (-1)^n f[n] exp(-i t n) (= value at t + pi).
cdouble dtft(const Filter1D& f, double t, bool shifted = false) {
  cdouble s = 0;
  for (size_t i = 0; i < f.taps.size(); ++i) {
    const int n = f.first + static_cast<int>(i);
    const double sign = (shifted && (n & 1)) ? -1.0 : 1.0;
    s += sign * f.taps[i] * std::polar(1.0, -t * n);
  }
  return s;
}

// Exact spline2 duals at angle t from the modulation-matrix solution.
void spline2_duals(double t, cdouble& h_dual, cdouble& g_dual) {
  static const Filter1D h = spline2_h(), g = spline2_g();
  const cdouble h0 = dtft(h, t), g0 = dtft(g, t), h1 = dtft(h, t, true), g1 = dtft(g, t, true);
  const cdouble det = h0 * g1 - g0 * h1;
  h_dual = std::conj(2.0 * g1 / det);
  g_dual = std::conj(-2.0 * h1 / det);
}

// Angle of bin k of an M-point DFT, reduced to [0, 2 pi).
double bin_angle(long long k, int size) { return 2.0 * kPi * static_cast<double>(k % size) / size; }

// Taps n in [centre - half, centre + half] of the inverse long DFT of a table.
Filter1D truncate_centred(const std::vector<cdouble>& table, int centre, int n_taps) {
  const int half = n_taps / 2;
  Filter1D f{centre - half, std::vector<double>(n_taps)};
  const int n_long = static_cast<int>(table.size());
  for (int i = 0; i < n_taps; ++i) {
    const int n = f.first + i;
    cdouble s = 0;
    for (int k = 0; k < n_long; ++k)
      s += table[k] * std::polar(1.0, bin_angle(static_cast<long long>(k) * ((n % n_long + n_long) % n_long), n_long));
    f.taps[i] = s.real() / n_long;
  }
  return f;
}

void require_even_size(int size, const char* what) {
  require(size >= 2 && size % 2 == 0,
          std::string(what) + ": slice size M must be even and >= 2, got " + std::to_string(size));
}

}  // namespace

Wavelet parse_wavelet(const std::string& name) {
  if (name == "haar") return Wavelet::kHaar;
  if (name == "spline2") return Wavelet::kSpline2;
  if (name == "cdf97") return Wavelet::kCdf97;
  throw Error("unknown wavelet '" + name + "' (known: haar, spline2, cdf97)");
}

std::string wavelet_name(Wavelet wavelet) {
  switch (wavelet) {
    case Wavelet::kHaar: return "haar";
    case Wavelet::kSpline2: return "spline2";
    case Wavelet::kCdf97: return "cdf97";
  }
  throw Error("invalid Wavelet value " + std::to_string(static_cast<int>(wavelet)));
}

std::vector<std::string> wavelet_names() { return {"haar", "spline2", "cdf97"}; }

int filter_support(Wavelet wavelet) {
  switch (wavelet) {
    case Wavelet::kHaar: return 2;
    case Wavelet::kSpline2: return 41;
    case Wavelet::kCdf97: return 9;
  }
  throw Error("invalid Wavelet value " + std::to_string(static_cast<int>(wavelet)));
}

int approximation_reach(Wavelet wavelet, int levels) {
  require(levels >= 1 && levels <= 24, "approximation_reach: levels must be in [1, 24], got " + std::to_string(levels));
  // R_1 .. R_7 as defined in the header (energy tolerance 1e-6, worst
  // position in the block), from the exact filters.
  static constexpr int kSpline2[] = {11, 22, 42, 83, 166, 332, 665};
  static constexpr int kCdf97[] = {7, 16, 32, 65, 130, 261, 522};
  const int* table = nullptr;
  switch (wavelet) {
    case Wavelet::kHaar: return 0;
    case Wavelet::kSpline2: table = kSpline2; break;
    case Wavelet::kCdf97: table = kCdf97; break;
    default: throw Error("invalid Wavelet value " + std::to_string(static_cast<int>(wavelet)));
  }
  if (levels <= 7) return table[levels - 1];
  return (table[6] + 1) << (levels - 7);
}

int max_levels(Wavelet wavelet, int size) {
  require_even_size(size, "wavelet levels");
  int levels = 0;
  for (;;) {
    const int j = levels + 1;
    if (j > 24 || size % (1 << (j + 1)) != 0) break;  // L_J = size >> j not an even integer
    if (4 * static_cast<int64_t>(approximation_reach(wavelet, j)) > size) break;
    levels = j;
  }
  return levels;
}

void check_levels(Wavelet wavelet, int size, int levels) {
  const int max = max_levels(wavelet, size);
  if (levels >= 0 && levels <= max) return;
  std::string why = "L_J = M/2^J must be even";
  if (levels > 0 && levels <= 24 && wavelet != Wavelet::kHaar) {
    why += ", and the level-J approximation's reach R_J = " + std::to_string(approximation_reach(wavelet, levels)) +
           " pixels must satisfy 4 R_J <= M (its point response within half the picture; deeper, the coarse "
           "stages wrap round the picture)";
  }
  throw Error("wavelet " + wavelet_name(wavelet) + " on a " + std::to_string(size) + " x " + std::to_string(size) +
              " slice: J = " + std::to_string(levels) + " levels refused, allowed 0.." + std::to_string(max) + " (" +
              why + ")");
}

FilterTaps filter_taps(Wavelet wavelet, int dual_taps) {
  switch (wavelet) {
    case Wavelet::kHaar: return haar_taps();
    case Wavelet::kCdf97: return cdf97_taps();
    case Wavelet::kSpline2: {
      require(dual_taps >= 1 && dual_taps <= 1001 && dual_taps % 2 == 1,
              "spline2 dual taps must be odd, 1..1001, got " + std::to_string(dual_taps));
      std::vector<cdouble> hd(kLongDft), gd(kLongDft);
      for (int k = 0; k < kLongDft; ++k) spline2_duals(bin_angle(k, kLongDft), hd[k], gd[k]);
      FilterTaps t;
      t.h = spline2_h();
      t.g = spline2_g();
      t.h_dual = truncate_centred(hd, 0, dual_taps);
      t.g_dual = truncate_centred(gd, 1, dual_taps);
      return t;
    }
  }
  throw Error("invalid Wavelet value " + std::to_string(static_cast<int>(wavelet)));
}

std::vector<std::complex<double>> filter_dft(const Filter1D& filter, int size) {
  require(size >= 1, "filter DFT length must be positive");
  std::vector<cdouble> out(size, 0.0);
  for (int k = 0; k < size; ++k) {
    cdouble s = 0;
    for (size_t i = 0; i < filter.taps.size(); ++i) {
      const long long n = filter.first + static_cast<long long>(i);
      const long long kn = (static_cast<long long>(k) * (((n % size) + size) % size)) % size;
      s += filter.taps[i] * std::polar(1.0, -bin_angle(kn, size));
    }
    out[k] = s;
  }
  return out;
}

FilterTables make_filter_tables(Wavelet wavelet, int size) {
  require_even_size(size, "filter bank");
  FilterTables t;
  if (wavelet == Wavelet::kSpline2) {
    t.h = filter_dft(spline2_h(), size);
    t.g = filter_dft(spline2_g(), size);
    t.h_dual.resize(size);
    t.g_dual.resize(size);
    for (int k = 0; k < size; ++k) spline2_duals(bin_angle(k, size), t.h_dual[k], t.g_dual[k]);
    return t;
  }
  const FilterTaps taps = filter_taps(wavelet);
  t.h = filter_dft(taps.h, size);
  t.g = filter_dft(taps.g, size);
  t.h_dual = filter_dft(taps.h_dual, size);
  t.g_dual = filter_dft(taps.g_dual, size);
  return t;
}

FilterBank make_filter_bank(Wavelet wavelet, int size) {
  const FilterTables t = make_filter_tables(wavelet, size);
  auto to_float = [](const std::vector<cdouble>& v) {
    std::vector<cfloat> out(v.size());
    for (size_t i = 0; i < v.size(); ++i) out[i] = cfloat(static_cast<float>(v[i].real()), static_cast<float>(v[i].imag()));
    return out;
  };
  FilterBank bank;
  bank.wavelet = wavelet;
  bank.size = size;
  bank.h = to_float(t.h);
  bank.g = to_float(t.g);
  bank.h_dual = to_float(t.h_dual);
  bank.g_dual = to_float(t.g_dual);
  return bank;
}

std::shared_ptr<const FilterBank> shared_filter_bank(Wavelet wavelet, int size) {
  static std::mutex mutex;
  static std::map<std::pair<int, int>, std::shared_ptr<const FilterBank>> cache;
  const auto key = std::make_pair(static_cast<int>(wavelet), size);
  {
    std::lock_guard<std::mutex> lock(mutex);
    if (auto it = cache.find(key); it != cache.end()) return it->second;
  }
  auto bank = std::make_shared<const FilterBank>(make_filter_bank(wavelet, size));  // throws on bad input
  std::lock_guard<std::mutex> lock(mutex);
  return cache.try_emplace(key, std::move(bank)).first->second;
}

}  // namespace fwvr
