#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "common/coding/detail_prediction.h"
#include "common/fft.h"
#include "tests/support/coded_view_support.h"

using namespace fwvr;
using namespace fwvr::coding;

namespace {

// c2r(X) / L^2: a Fourier band's spatial coefficients (server/band_encoder.cpp's convention).
std::vector<float> spatial(const HalfSpectrum& x) {
  const int L = x.size();
  AlignedVector<cfloat> in(x.data(), x.data() + x.count());
  AlignedVector<float> out(static_cast<size_t>(L) * L);
  FftPlan::c2r_2d(L, L, FftEffort::kEstimate).execute_c2r(in.data(), out.data());
  std::vector<float> c(out.begin(), out.end());
  for (float& v : c) v /= static_cast<float>(L) * static_cast<float>(L);
  return c;
}

double energy(const std::vector<float>& x) {
  double e = 0;
  for (float v : x) e += static_cast<double>(v) * v;
  return e;
}

// The client's side for a unit coefficient: A_J and the coded levels'
// predicted details (zero elsewhere) through the inverse prediction and the
// synthesis, levels below finest_level unpredicted; the M x M picture.
std::vector<float> synthesise_unit(Wavelet w, int M, int J, int finest, const CodedBandInfo& unit, int r, int c) {
  std::vector<float> a(static_cast<size_t>(M >> J) * (M >> J), 0.f);
  if (unit.kind == BandKind::kApproximation) a[static_cast<size_t>(r) * (M >> J) + c] = 1.f;
  for (int j = J; j >= 1; --j) {
    const int L = M >> j;
    std::vector<std::vector<float>> d(3, std::vector<float>(static_cast<size_t>(L) * L, 0.f));
    if (unit.kind != BandKind::kApproximation && unit.level == j)
      d[static_cast<int>(unit.kind) - 1][static_cast<size_t>(r) * L + c] = 1.f;
    if (j >= finest) predict_inverse(w, a.data(), d[0].data(), d[1].data(), d[2].data(), L);
    std::vector<float> finer(4 * static_cast<size_t>(L) * L);
    wavelet_synthesis(w, a.data(), d[0].data(), d[1].data(), d[2].data(), L, finer.data());
    a.swap(finer);
  }
  return a;
}

}  // namespace

TEST_CASE("detail prediction: forward then inverse gives the bands back to float rounding", "[coding]") {
  // Each band gets at most two predictions (taps summing to under 0.3 in
  // magnitude) added and taken away again: a few float roundings of values
  // up to ~100 (1e-5 of the peak allowed, measured below 3e-6).
  std::mt19937 rng(7);
  for (const Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2})
    for (int L : {1, 2, 3, 4, 5, 8, 32}) {
      const size_t n = static_cast<size_t>(L) * L;
      std::vector<float> a(n), d[3], e[3];
      auto uniform = [&] { return std::uniform_real_distribution<float>(-100.f, 100.f)(rng); };
      for (float& v : a) v = uniform();
      for (int k = 0; k < 3; ++k) {
        d[k].resize(n);
        for (float& v : d[k]) v = uniform();
        e[k] = d[k];
      }
      predict_forward(w, a.data(), e[0].data(), e[1].data(), e[2].data(), L);
      if (L >= 3) CHECK(e[0] != d[0]);
      predict_inverse(w, a.data(), e[0].data(), e[1].data(), e[2].data(), L);
      double worst = 0;
      for (int k = 0; k < 3; ++k)
        for (size_t i = 0; i < n; ++i) worst = std::max(worst, std::fabs(static_cast<double>(e[k][i]) - d[k][i]));
      INFO(wavelet_name(w) << ", L = " << L << ": worst " << worst);
      CHECK(worst < 1e-5 * 100);
    }
}

TEST_CASE("detail prediction: the predictors are the documented filters, Haar's to the bit", "[coding]") {
  // A unit at s_0 of one row gives d'_n = p_-n (P(s)_n = sum_i p_i s_n+i),
  // on a row of L = 16 (no wrap reaches the taps); Haar's prediction of a
  // random row equals (s_n+1 - s_n-1) / 8 exactly (its taps scale exactly).
  const int L = 16;
  const double a = 15.0 / 256, b = -7.0 / 768;
  const std::vector<std::pair<Wavelet, std::vector<std::pair<int, double>>>> want = {
      {Wavelet::kHaar, {{-1, -1.0 / 8}, {1, 1.0 / 8}}},
      {Wavelet::kSpline2, {{-2, b}, {-1, a}, {0, -a - b}, {1, -a - b}, {2, a}, {3, b}}}};
  for (const auto& [w, taps] : want) {
    std::vector<float> s(static_cast<size_t>(L) * L, 0.f), zero(s.size(), 0.f), d1 = zero, d2 = zero, d3 = zero;
    s[5 * L + 8] = 1.f;  // row 5, column 8
    predict_forward(w, s.data(), d1.data(), d2.data(), d3.data(), L);
    for (int c = 0; c < L; ++c) {
      double p = 0;
      for (const auto& [i, v] : taps)
        if (c + i == 8) p = v;
      INFO(wavelet_name(w) << " column " << c);
      CHECK(d1[5 * L + c] == Approx(p).margin(1e-9));
    }
    CHECK(d2[4 * L + 8] == Approx(w == Wavelet::kHaar ? 1.0 / 8 : -a - b).margin(1e-9));  // P_r: row 4 sees s at i = +1
  }
  std::mt19937 rng(3);
  std::vector<float> s(static_cast<size_t>(L) * L), d1(s.size(), 0.f), d2 = d1, d3 = d1;
  for (float& v : s) v = std::uniform_real_distribution<float>(-50.f, 50.f)(rng);
  predict_forward(Wavelet::kHaar, s.data(), d1.data(), d2.data(), d3.data(), L);
  for (int r = 0; r < L; ++r)
    for (int c = 0; c < L; ++c) {
      const float* x = &s[static_cast<size_t>(r) * L];
      CHECK(d1[static_cast<size_t>(r) * L + c] == (1.f / 8.f) * (x[(c + 1) % L] - x[(c + L - 1) % L]));
    }
}

TEST_CASE("detail prediction: the synthesis of the Fourier FWD's level-2 bands is its level-1 approximation",
          "[coding]") {
  // The index, sign and kind conventions of wavelet_synthesis against the
  // method's FWD (server/fourier_wavelet_decomposition.h): A_1 of a J = 1
  // decomposition from the bands of a J = 2 one, on the phantom view (M =
  // 128 for spline2: its level-2 reach needs 4 R_2 <= M).
  for (const Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2}) {
    const int M = w == Wavelet::kHaar ? 64 : 128;
    const testing::CodedTestView v2 = testing::coded_test_view(M, w, 2);
    const WaveletBands b1 = fourier_wavelet_decompose(v2.a0, make_filter_bank(w, M), 1);
    const std::vector<float> a2 = spatial(v2.bands.approximation);
    const std::vector<float> d1 = spatial(v2.bands.details[1][0]), d2 = spatial(v2.bands.details[1][1]),
                             d3 = spatial(v2.bands.details[1][2]);
    std::vector<float> a1(static_cast<size_t>(M / 2) * (M / 2));
    wavelet_synthesis(w, a2.data(), d1.data(), d2.data(), d3.data(), M / 4, a1.data());
    const std::vector<float> want = spatial(b1.approximation);
    double worst = 0, peak = 0;
    for (size_t i = 0; i < want.size(); ++i) {
      worst = std::max(worst, std::fabs(static_cast<double>(a1[i]) - want[i]));
      peak = std::max(peak, std::fabs(static_cast<double>(want[i])));
    }
    INFO(wavelet_name(w) << ": worst " << worst << " of peak " << peak);
    REQUIRE(peak > 1);
    CHECK(worst < 1e-5 * peak);  // float FFTs of M = 64: ~1e-6 of the peak
  }
}

TEST_CASE("detail prediction: the phantom view's predicted details hold a fraction of the details' energy",
          "[coding]") {
  // The point of the prediction: a smooth picture's details are mostly its
  // low-order polynomial part, which the prediction removes. The phantom
  // view is the hard case (uniform ellipsoids: edges of unbounded slope).
  // Haar: each level's predicted details keep 0.43-0.62 of the energy,
  // with the sign flipped 2.1-2.4 (measured). Spline2 (two vanishing
  // moments already): 0.83-0.94, flipped 1.11-1.30 (measured; at 512^2 views
  // of the real volumes, where the prediction pays most, the numpy model of
  // docs/results/detail_prediction_model_2026-12-25e/ gives 0.50 on the CT head).
  const int J = 3;
  for (const Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2}) {
    const int M = w == Wavelet::kHaar ? 128 : 256;  // spline2's level-3 reach: 4 R_3 <= M
    const testing::CodedTestView v = testing::coded_test_view(M, w, J);
    std::vector<float> a = spatial(v.bands.approximation);
    for (int j = J; j >= 1; --j) {
      const int L = M >> j;
      std::vector<float> d[3], p[3], q[3];
      for (int k = 0; k < 3; ++k) d[k] = p[k] = spatial(v.bands.details[j - 1][k]);
      predict_forward(w, a.data(), p[0].data(), p[1].data(), p[2].data(), L);
      // The sign flipped: d - P(s), the inverse applied to the unpredicted bands.
      for (int k = 0; k < 3; ++k) q[k] = d[k];
      predict_inverse(w, a.data(), q[0].data(), q[1].data(), q[2].data(), L);
      const double before = energy(d[0]) + energy(d[1]) + energy(d[2]);
      const double after = energy(p[0]) + energy(p[1]) + energy(p[2]);
      const double flipped = energy(q[0]) + energy(q[1]) + energy(q[2]);
      INFO(wavelet_name(w) << " level " << j << ": predicted / plain detail energy " << after / before
                           << ", sign flipped " << flipped / before);
      CHECK(after < (w == Wavelet::kHaar ? 0.8 : 0.95) * before);
      CHECK(flipped > 1.05 * before);
      std::vector<float> finer(4 * static_cast<size_t>(L) * L);
      wavelet_synthesis(w, a.data(), d[0].data(), d[1].data(), d[2].data(), L, finer.data());
      a.swap(finer);
    }
  }
}

TEST_CASE("detail prediction: the band gains are the energies of the client's synthesis of a unit", "[coding]") {
  // predicted_gains (products of 1-D energies) against the 2-D synthesis of
  // a unit coefficient at two positions, for every band and for the finest
  // coded level 1 and 2.
  const int M = 32, J = 3;
  for (const Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2})
    for (int finest : {1, 2}) {
      const std::vector<CodedBandInfo> order = coded_band_order(M, J, 1);
      const std::vector<double> gains = predicted_gains(w, M, J, finest, order);
      REQUIRE(gains.size() == order.size());
      for (size_t b = 0; b < order.size(); ++b) {
        for (const auto& [r, c] : {std::pair{0, 0}, std::pair{1, 2}}) {
          const double e = energy(synthesise_unit(w, M, J, finest, order[b], r, c));
          INFO(wavelet_name(w) << ", finest " << finest << ", band " << b << " (level " << order[b].level
                               << ", kind " << static_cast<int>(order[b].kind) << ") at " << r << ", " << c << ": "
                               << e << " vs " << gains[b]);
          CHECK(std::fabs(e - gains[b]) < 1e-5 * gains[b]);
        }
      }
      // Haar: a unit of the predicted transform's approximation spreads into
      // its details: more energy than Haar's orthonormal 1.
      if (w == Wavelet::kHaar) CHECK(gains[0] > 1.01);
    }
}

TEST_CASE("detail prediction: layout option bit 4 round-trips on Haar and spline2 views and is refused on cdf97",
          "[coding]") {
  for (const Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2}) {
    CodedLayout l;
    l.wavelet = w;
    l.size = 128;  // spline2's level-2 reach needs M >= 88
    l.levels = 2;
    l.planes = 10;
    l.delta = 0.5f;
    l.image_range = 100.f;
    l.lazy_refinement = l.zero_block = l.packed_refinement = l.one_estimator = true;
    l.bands = coded_band_order(128, 2, 1);
    for (CodedBandInfo& b : l.bands) b.step = 0.25f;
    const std::vector<uint8_t> plain = serialise_layout(l);
    l.detail_prediction = true;
    const std::vector<uint8_t> bytes = serialise_layout(l);
    REQUIRE(bytes.size() == plain.size());
    CHECK(bytes[10] == (plain[10] | 16));
    CHECK(parse_layout(bytes).detail_prediction);
    CHECK_FALSE(parse_layout(plain).detail_prediction);
    // The same bit on a cdf97 view (the wavelet byte changed) is refused.
    std::vector<uint8_t> cdf97 = bytes;
    cdf97[4] = 2;
    CHECK_THROWS_WITH(parse_layout(cdf97), Catch::Contains("detail prediction on a cdf97 view"));
    CodedLayout other = l;
    other.wavelet = Wavelet::kCdf97;
    CHECK_THROWS_WITH(validate_layout(other), Catch::Contains("detail prediction"));
  }
  CHECK_THROWS_WITH(predict_forward(Wavelet::kCdf97, nullptr, nullptr, nullptr, nullptr, 4),
                    Catch::Contains("no predictor"));
}
