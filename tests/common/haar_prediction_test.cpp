#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "common/coding/haar_prediction.h"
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
// Haar synthesis, levels below finest_level unpredicted; the M x M picture.
std::vector<float> synthesise_unit(int M, int J, int finest, const CodedBandInfo& unit, int r, int c) {
  std::vector<float> a(static_cast<size_t>(M >> J) * (M >> J), 0.f);
  if (unit.kind == BandKind::kApproximation) a[static_cast<size_t>(r) * (M >> J) + c] = 1.f;
  for (int j = J; j >= 1; --j) {
    const int L = M >> j;
    std::vector<std::vector<float>> d(3, std::vector<float>(static_cast<size_t>(L) * L, 0.f));
    if (unit.kind != BandKind::kApproximation && unit.level == j)
      d[static_cast<int>(unit.kind) - 1][static_cast<size_t>(r) * L + c] = 1.f;
    if (j >= finest) haar_predict_inverse(a.data(), d[0].data(), d[1].data(), d[2].data(), L);
    std::vector<float> finer(4 * static_cast<size_t>(L) * L);
    haar_synthesis(a.data(), d[0].data(), d[1].data(), d[2].data(), L, finer.data());
    a.swap(finer);
  }
  return a;
}

}  // namespace

TEST_CASE("Haar prediction: forward then inverse gives the bands back to float rounding", "[coding]") {
  // Each band gets at most two predictions of 2 taps / 8 added and taken
  // away again: a few float roundings of values up to ~100 (1e-5 of the peak
  // allowed, measured below 2e-6).
  std::mt19937 rng(7);
  for (int L : {1, 2, 3, 4, 8, 32}) {
    const size_t n = static_cast<size_t>(L) * L;
    std::vector<float> a(n), d[3], e[3];
    auto uniform = [&] { return std::uniform_real_distribution<float>(-100.f, 100.f)(rng); };
    for (float& v : a) v = uniform();
    for (int k = 0; k < 3; ++k) {
      d[k].resize(n);
      for (float& v : d[k]) v = uniform();
      e[k] = d[k];
    }
    haar_predict_forward(a.data(), e[0].data(), e[1].data(), e[2].data(), L);
    if (L >= 3) CHECK(e[0] != d[0]);
    haar_predict_inverse(a.data(), e[0].data(), e[1].data(), e[2].data(), L);
    double worst = 0;
    for (int k = 0; k < 3; ++k)
      for (size_t i = 0; i < n; ++i) worst = std::max(worst, std::fabs(static_cast<double>(e[k][i]) - d[k][i]));
    INFO("L = " << L << ": worst " << worst);
    CHECK(worst < 1e-5 * 100);
  }
}

TEST_CASE("Haar prediction: the Haar synthesis of the Fourier FWD's level-2 bands is its level-1 approximation",
          "[coding]") {
  // The index, sign and kind conventions of haar_synthesis against the
  // method's FWD (server/fourier_wavelet_decomposition.h): A_1 of a J = 1
  // decomposition from the bands of a J = 2 one, on the phantom view.
  const int M = 64;
  const testing::CodedTestView v2 = testing::coded_test_view(M, Wavelet::kHaar, 2);
  const WaveletBands b1 = fourier_wavelet_decompose(v2.a0, make_filter_bank(Wavelet::kHaar, M), 1);
  const std::vector<float> a2 = spatial(v2.bands.approximation);
  const std::vector<float> d1 = spatial(v2.bands.details[1][0]), d2 = spatial(v2.bands.details[1][1]),
                           d3 = spatial(v2.bands.details[1][2]);
  std::vector<float> a1(static_cast<size_t>(M / 2) * (M / 2));
  haar_synthesis(a2.data(), d1.data(), d2.data(), d3.data(), M / 4, a1.data());
  const std::vector<float> want = spatial(b1.approximation);
  double worst = 0, peak = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    worst = std::max(worst, std::fabs(static_cast<double>(a1[i]) - want[i]));
    peak = std::max(peak, std::fabs(static_cast<double>(want[i])));
  }
  INFO("worst " << worst << " of peak " << peak);
  REQUIRE(peak > 1);
  CHECK(worst < 1e-5 * peak);  // float FFTs of M = 64: ~1e-6 of the peak
}

TEST_CASE("Haar prediction: the phantom view's predicted details hold a fraction of the Haar details' energy",
          "[coding]") {
  // The point of the prediction: a smooth picture's Haar details are its
  // slopes, which the prediction removes. The phantom view is the hard
  // case (uniform ellipsoids: edges of unbounded slope), and there each
  // level's predicted details keep 0.43-0.62 of the energy (measured); the
  // prediction with its sign flipped gives 2.1-2.4.
  const int M = 128, J = 3;
  const testing::CodedTestView v = testing::coded_test_view(M, Wavelet::kHaar, J);
  std::vector<float> a = spatial(v.bands.approximation);
  for (int j = J; j >= 1; --j) {
    const int L = M >> j;
    std::vector<float> d[3], p[3];
    for (int k = 0; k < 3; ++k) d[k] = p[k] = spatial(v.bands.details[j - 1][k]);
    haar_predict_forward(a.data(), p[0].data(), p[1].data(), p[2].data(), L);
    const double before = energy(d[0]) + energy(d[1]) + energy(d[2]);
    const double after = energy(p[0]) + energy(p[1]) + energy(p[2]);
    INFO("level " << j << ": predicted / Haar detail energy " << after / before);
    CHECK(after < 0.8 * before);
    std::vector<float> finer(4 * static_cast<size_t>(L) * L);
    haar_synthesis(a.data(), d[0].data(), d[1].data(), d[2].data(), L, finer.data());
    a.swap(finer);
  }
}

TEST_CASE("Haar prediction: the band gains are the energies of the client's synthesis of a unit", "[coding]") {
  // haar_predicted_gains (products of 1-D energies) against the 2-D
  // synthesis of a unit coefficient at two positions, for every band and
  // for the finest coded level 1 and 2.
  const int M = 32, J = 3;
  for (int finest : {1, 2}) {
    const std::vector<CodedBandInfo> order = coded_band_order(M, J, 1);
    const std::vector<double> gains = haar_predicted_gains(M, J, finest, order);
    REQUIRE(gains.size() == order.size());
    for (size_t b = 0; b < order.size(); ++b) {
      for (const auto [r, c] : {std::pair{0, 0}, std::pair{1, 2}}) {
        const double e = energy(synthesise_unit(M, J, finest, order[b], r, c));
        INFO("finest " << finest << ", band " << b << " (level " << order[b].level << ", kind "
                       << static_cast<int>(order[b].kind) << ") at " << r << ", " << c << ": " << e << " vs "
                       << gains[b]);
        CHECK(std::fabs(e - gains[b]) < 1e-5 * gains[b]);
      }
    }
    // A unit of the predicted transform's approximation spreads into its
    // details: more energy than Haar's orthonormal 1.
    CHECK(gains[0] > 1.01);
  }
}

TEST_CASE("Haar prediction: layout option bit 4 round-trips on a Haar view and is refused on the others", "[coding]") {
  CodedLayout l;
  l.wavelet = Wavelet::kHaar;
  l.size = 64;
  l.levels = 2;
  l.planes = 10;
  l.delta = 0.5f;
  l.image_range = 100.f;
  l.lazy_refinement = l.zero_block = l.packed_refinement = l.one_estimator = true;
  l.bands = coded_band_order(64, 2, 1);
  for (CodedBandInfo& b : l.bands) b.step = 0.25f;
  const std::vector<uint8_t> plain = serialise_layout(l);
  l.haar_prediction = true;
  const std::vector<uint8_t> bytes = serialise_layout(l);
  REQUIRE(bytes.size() == plain.size());
  CHECK(bytes[10] == (plain[10] | 16));
  CHECK(parse_layout(bytes).haar_prediction);
  CHECK_FALSE(parse_layout(plain).haar_prediction);
  // The same bit on a cdf97 view (the wavelet byte changed) is refused.
  std::vector<uint8_t> cdf97 = bytes;
  cdf97[4] = 2;
  CHECK_THROWS_WITH(parse_layout(cdf97), Catch::Contains("Haar prediction"));
  CodedLayout other = l;
  other.wavelet = Wavelet::kCdf97;
  CHECK_THROWS_WITH(validate_layout(other), Catch::Contains("Haar prediction"));
}
