#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <limits>
#include <random>

#include "client/dequantiser.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/wavelet_filters.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/quantiser.h"

using namespace fwvr;

namespace {

// Per-component bound of common/quantised_band.h: |x - x'| <= scale/2 + 2^-24 |x'|
// (rounding to the nearest step, then the float product q * scale). The
// extra 1e-6 scale covers the double division's rounding at exact ties.
double check_band_error(const HalfSpectrum& x, const QuantisedBand& q, const HalfSpectrum& y) {
  const float* a = reinterpret_cast<const float*>(x.data());
  const float* b = reinterpret_cast<const float*>(y.data());
  double worst_steps = 0;
  bool ok = true;
  for (size_t i = 0; i < 2 * x.count(); ++i) {
    const double err = std::abs(double(a[i]) - b[i]);
    const double bound = 0.5 * q.scale * (1 + 1e-6) + std::ldexp(std::abs(double(b[i])), -24);
    if (err > bound) ok = false;
    if (q.scale > 0) worst_steps = std::max(worst_steps, err / q.scale);
  }
  CHECK(ok);
  return worst_steps;
}

// A smooth positive "projection": sum of Gaussian blobs on a background, so
// A_0 has a DC term ~1e4 times its high-frequency content (as real slices do).
HalfSpectrum realistic_spectrum(int M) {
  AlignedVector<float> img(static_cast<size_t>(M) * M);
  for (int r = 0; r < M; ++r)
    for (int c = 0; c < M; ++c) {
      const double x = (c - M / 2.0) / M, y = (r - M / 2.0) / M;
      double v = 30.0 * std::exp(-(x * x + y * y) / 0.05) + 5.0 * std::exp(-((x - 0.2) * (x - 0.2) + y * y) / 0.002);
      v += (std::abs(x) < 0.3 && std::abs(y - 0.1) < 0.05) ? 10.0 : 0.0;  // a sharp slab edge
      img[static_cast<size_t>(r) * M + c] = static_cast<float>(v);
    }
  HalfSpectrum s(M);
  FftPlan::r2c_3d(1, M, M, FftEffort::kEstimate).execute_r2c(img.data(), s.data());
  return s;
}

}  // namespace

TEST_CASE("Quantiser error is at most half a step on random bands", "[quantiser]") {
  std::mt19937 rng(3);
  std::normal_distribution<float> g(0.f, 1.f);
  for (int L : {2, 8, 64, 128}) {
    HalfSpectrum x(L);
    for (size_t i = 0; i < x.count(); ++i) x.data()[i] = {g(rng) * 100.f, g(rng) * 100.f};
    const QuantisedBand q = quantise_band(x, 1, BandKind::kDetail3);
    CHECK(q.size == L);
    CHECK(q.values.size() == 2 * x.count());
    int max_q = 0;
    for (int16_t v : q.values) max_q = std::max(max_q, std::abs(int(v)));
    CHECK(max_q == 32767);  // the largest component uses the full range
    const double steps = check_band_error(x, q, dequantise_band(q));
    CHECK(steps <= 0.5 + 1e-3);
  }
}

TEST_CASE("Quantiser on realistic bands (huge DC) and every band of a decomposition", "[quantiser]") {
  const int M = 256;
  const HalfSpectrum a0 = realistic_spectrum(M);
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const FilterBank bank = make_filter_bank(w, M);
    const WaveletBands bands = fourier_wavelet_decompose(a0, bank, 3);
    auto round_trip = [&](const HalfSpectrum& b, int level, BandKind kind) {
      const QuantisedBand q = quantise_band(b, level, kind);
      CHECK(q.level == level);
      CHECK(q.kind == kind);
      const HalfSpectrum y = dequantise_band(q);
      REQUIRE(y.size() == b.size());
      return check_band_error(b, q, y);
    };
    double worst = round_trip(bands.approximation, 3, BandKind::kApproximation);
    for (int j = 1; j <= 3; ++j)
      for (int d = 0; d < 3; ++d)
        worst = std::max(worst, round_trip(bands.details[j - 1][d], j, static_cast<BandKind>(d + 1)));
    const QuantisedBand qa = quantise_band(bands.approximation, 3, BandKind::kApproximation);
    std::printf("[measured] %s realistic bands: worst error %.4f steps; approximation scale %.3g (DC %.3g)\n",
                wavelet_name(w).c_str(), worst, qa.scale, std::abs(bands.approximation(0, 0)));
    CHECK(worst <= 0.5 + 1e-3);
  }
}

TEST_CASE("All-zero band quantises to scale 0 and back to zeros", "[quantiser]") {
  HalfSpectrum z(16);
  const QuantisedBand q = quantise_band(z, 2, BandKind::kDetail1);
  CHECK(q.scale == 0.f);
  for (int16_t v : q.values) CHECK(v == 0);
  const HalfSpectrum y = dequantise_band(q);
  for (size_t i = 0; i < y.count(); ++i) CHECK(y.data()[i] == cfloat(0.f, 0.f));
}

TEST_CASE("Quantiser and dequantiser refuse bad input", "[quantiser]") {
  HalfSpectrum x(8);
  x(1, 1) = {std::numeric_limits<float>::quiet_NaN(), 0.f};
  CHECK_THROWS_AS(quantise_band(x, 1, BandKind::kDetail1), Error);
  x(1, 1) = {std::numeric_limits<float>::infinity(), 0.f};
  CHECK_THROWS_AS(quantise_band(x, 1, BandKind::kDetail1), Error);
  CHECK_THROWS_AS(quantise_band(HalfSpectrum(8), 0, BandKind::kDetail1), Error);
  CHECK_THROWS_AS(quantise_band(HalfSpectrum(), 1, BandKind::kDetail1), Error);

  const QuantisedBand good = quantise_band(HalfSpectrum(8), 1, BandKind::kDetail1);
  CHECK_NOTHROW(dequantise_band(good));
  using Catch::Matchers::Contains;
  auto bad = [&](auto mutate) {
    QuantisedBand b = good;
    mutate(b);
    return b;
  };
  CHECK_THROWS_WITH(dequantise_band(bad([](QuantisedBand& b) { b.size = 7; })), Contains("even"));
  CHECK_THROWS_AS(dequantise_band(bad([](QuantisedBand& b) { b.size = 0; })), Error);
  CHECK_THROWS_AS(dequantise_band(bad([](QuantisedBand& b) { b.size = -8; })), Error);
  CHECK_THROWS_WITH(dequantise_band(bad([](QuantisedBand& b) { b.size = 16; })), Contains("expected"));
  CHECK_THROWS_AS(dequantise_band(bad([](QuantisedBand& b) { b.values.pop_back(); })), Error);
  CHECK_THROWS_AS(dequantise_band(bad([](QuantisedBand& b) { b.scale = -1.f; })), Error);
  CHECK_THROWS_AS(dequantise_band(bad([](QuantisedBand& b) { b.scale = std::numeric_limits<float>::quiet_NaN(); })), Error);
  CHECK_THROWS_AS(dequantise_band(bad([](QuantisedBand& b) { b.scale = std::numeric_limits<float>::infinity(); })), Error);
  CHECK_THROWS_AS(dequantise_band(bad([](QuantisedBand& b) { b.level = 0; })), Error);
  CHECK_THROWS_AS(dequantise_band(bad([](QuantisedBand& b) { b.values[3] = -32768; })), Error);
  CHECK_THROWS_AS(dequantise_band(bad([](QuantisedBand& b) { b.size = 1 << 30; })), Error);  // no allocation first
}
