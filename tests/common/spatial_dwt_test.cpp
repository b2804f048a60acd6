#include <catch2/catch.hpp>

#include <cmath>
#include <random>
#include <vector>

#include "common/coding/spatial_dwt.h"

using namespace fwvr;
using namespace fwvr::coding;

TEST_CASE("spatial DWT: forward then inverse gives the input back to float rounding", "[coding]") {
  // Lifting in double, stored in float after every 1-D pass: the round trip
  // loses a few float roundings per level (measured below 4e-7 of the peak);
  // allowed: 1e-5 of the peak.
  std::mt19937 rng(2);
  for (int L : {8, 16, 32, 64}) {
    for (int K = 1; K <= 3 && (L >> K) >= 1; ++K) {
      std::vector<float> x(static_cast<size_t>(L) * L);
      for (float& v : x) v = std::uniform_real_distribution<float>(-100.f, 100.f)(rng);
      std::vector<float> y = x;
      spatial_dwt_forward(y.data(), L, K);
      CHECK(y != x);
      spatial_dwt_inverse(y.data(), L, K);
      double worst = 0;
      for (size_t i = 0; i < x.size(); ++i) worst = std::max(worst, std::fabs(static_cast<double>(y[i]) - x[i]));
      INFO("L = " << L << ", K = " << K << ": worst " << worst);
      CHECK(worst < 1e-5 * 100);
    }
  }
}

TEST_CASE("spatial DWT: a constant goes to the top approximation alone, 2^K times larger", "[coding]") {
  // Orthonormal scaling: each level multiplies a constant by sqrt(2) per axis.
  const int L = 32, K = 2;
  std::vector<float> x(static_cast<size_t>(L) * L, 3.f);
  spatial_dwt_forward(x.data(), L, K);
  const SpatialBandRect top = spatial_band_rect(L, K, BandKind::kApproximation);
  REQUIRE(top.size == 8);
  for (int r = 0; r < L; ++r)
    for (int c = 0; c < L; ++c) {
      const bool in_top = r < top.size && c < top.size;
      INFO("(" << r << ", " << c << ")");
      CHECK(x[static_cast<size_t>(r) * L + c] == Approx(in_top ? 12.0 : 0.0).margin(1e-4));
    }
}

TEST_CASE("spatial DWT: band energies against the inverse of a unit coefficient", "[coding]") {
  // Brute force: put 1 in one coefficient of the band, invert, sum the
  // squares; the same at two positions (periodic: the energy does not depend
  // on where). Tolerance: float storage of the inverse (1e-5 relative).
  const int L = 32, K = 2;
  for (int level = 1; level <= K; ++level)
    for (BandKind kind : {BandKind::kApproximation, BandKind::kDetail1, BandKind::kDetail2, BandKind::kDetail3}) {
      if (kind == BandKind::kApproximation && level != K) continue;
      const SpatialBandRect rect = spatial_band_rect(L, level, kind);
      const double expected = spatial_band_energy(L, K, level, kind);
      for (int pos : {0, 5}) {
        std::vector<float> x(static_cast<size_t>(L) * L, 0.f);
        const int r = rect.row + pos % rect.size, c = rect.col + (2 * pos + 1) % rect.size;
        x[static_cast<size_t>(r) * L + c] = 1.f;
        spatial_dwt_inverse(x.data(), L, K);
        double e = 0;
        for (float v : x) e += static_cast<double>(v) * v;
        INFO("level " << level << " kind " << static_cast<int>(kind) << " at " << pos);
        CHECK(e == Approx(expected).epsilon(1e-5));
        // Near-orthonormal: every band's energy within 30 % of 1.
        CHECK(std::fabs(expected - 1.0) < 0.3);
      }
    }
}
