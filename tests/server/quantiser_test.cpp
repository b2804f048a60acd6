#include <catch2/catch.hpp>

#include <bit>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <limits>
#include <random>

#include "client/dequantiser.h"
#include "common/coding/bitplane_coder.h"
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

TEST_CASE("Coded-stream row kernels: SSE4.1 and AVX2 give the scalar kernel's results bit for bit", "[coding]") {
  // Rows of 8 with magnitudes over 40 binades (the error sum's order shows
  // in its last bits), zeros of both signs, integers (floor exact), values
  // at the 2^30 limit, NaN and infinities; each kernel on copies of the same
  // flags. Everything is compared exactly: the stream must not depend on the CPU.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> expo(-20, 20);
  const std::vector<float> special = {0.f, -0.f, 1.f, -1.f, 2.f, 3.f, 1073741823.f, 1073741824.f, -2e9f,
                                      std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity(),
                                      std::numeric_limits<float>::quiet_NaN(), 1e-40f, 0.999999f};
  const double max_u = std::ldexp(1.0, coding::kMaxPlanes);
  const QuantiseRow8 reference = quantise_row8_kernel(RowKernel::kScalar);
  REQUIRE(reference != nullptr);
  int compared = 0;
  for (RowKernel k : {RowKernel::kSse41, RowKernel::kAvx2}) {
    const QuantiseRow8 kernel = quantise_row8_kernel(k);
    if (!kernel) {
      WARN("kernel " << static_cast<int>(k) << " not available here");
      continue;
    }
    for (int trial = 0; trial < 20000; ++trial) {
      float c[8];
      for (float& v : c) {
        v = static_cast<float>((rng() & 1 ? 1 : -1) * std::exp2(expo(rng)));
        if (rng() % 16 == 0) v = special[rng() % special.size()];
      }
      const float c_scale = trial % 3 == 0 ? 1.f : static_cast<float>(std::exp2(expo(rng) / 4));
      const double inv = std::exp2(expo(rng) / 2);
      double absu[2][8];
      uint32_t mag[2][8];
      uint8_t top[2][8];
      uint16_t flags[2][8];
      double e[2] = {0.25, 0.25};
      bool ok[2] = {true, true};
      for (int s = 0; s < 2; ++s)
        for (int i = 0; i < 8; ++i) flags[s][i] = static_cast<uint16_t>(i % 3 == 0 ? coding::kSig : 0);
      const uint32_t any0 = reference(c, c_scale, inv, max_u, absu[0], mag[0], top[0], flags[0], e[0], ok[0]);
      const uint32_t any1 = kernel(c, c_scale, inv, max_u, absu[1], mag[1], top[1], flags[1], e[1], ok[1]);
      INFO("kernel " << static_cast<int>(k) << " trial " << trial);
      REQUIRE(any0 == any1);
      REQUIRE(ok[0] == ok[1]);
      REQUIRE(std::memcmp(mag[0], mag[1], sizeof mag[0]) == 0);
      REQUIRE(std::memcmp(top[0], top[1], sizeof top[0]) == 0);
      REQUIRE(std::memcmp(flags[0], flags[1], sizeof flags[0]) == 0);
      if (ok[0]) {  // (the encoder throws otherwise: |u| and e of a NaN row are never used)
        REQUIRE(std::memcmp(absu[0], absu[1], sizeof absu[0]) == 0);
        REQUIRE(std::bit_cast<uint64_t>(e[0]) == std::bit_cast<uint64_t>(e[1]));
      }
      ++compared;
    }
  }
  CHECK(compared > 0);
}

TEST_CASE("Coded-stream row kernels: the scalar kernel follows the formulas", "[coding]") {
  // u = -2.5, 0.75, 7, -0 (and four more): q = floor |u|, its bit width,
  // the sign flag, and the error sum in the documented order.
  const float c[8] = {-5.f, 1.5f, 14.f, -0.f, 3.f, 1e-3f, -64.f, 2.f};
  double absu[8];
  uint32_t mag[8];
  uint8_t top[8];
  uint16_t flags[8] = {coding::kSig, 0, 0xFFFF, 0, coding::kNbW, 0, 0, coding::kNeg};  // overwritten
  double e = 0;
  bool ok = true;
  const uint32_t any = quantise_row8_kernel(RowKernel::kScalar)(c, 1.f, 0.5, 1024.0, absu, mag, top, flags, e, ok);
  const uint32_t want_mag[8] = {2, 0, 7, 0, 1, 0, 32, 1};
  const uint8_t want_top[8] = {2, 0, 3, 0, 1, 0, 6, 1};
  for (int i = 0; i < 8; ++i) {
    INFO("column " << i);
    CHECK(absu[i] == std::fabs(static_cast<double>(c[i]) * 0.5));
    CHECK(mag[i] == want_mag[i]);
    CHECK(top[i] == want_top[i]);
    CHECK(flags[i] == (c[i] < 0 ? coding::kNeg : 0));
  }
  CHECK(any == (2u | 7u | 1u | 32u));
  CHECK(ok);
  double even = 0, odd = 0;
  for (int i = 0; i < 8; i += 2) even += absu[i] * absu[i], odd += absu[i + 1] * absu[i + 1];
  CHECK(e == even + odd);
  double too_big = 0;
  const float big[8] = {2048.f, 0, 0, 0, 0, 0, 0, 0};
  CHECK(quantise_row8_kernel(RowKernel::kScalar)(big, 1.f, 1.0, 1024.0, absu, mag, top, flags, too_big, ok) == 0);
  CHECK_FALSE(ok);
}

TEST_CASE("Coded-stream row kernels: a band row is its blocks in turn, the same on every kernel", "[coding]") {
  // Rows of n = 4 (a 4 x 4 band), 8, 12 (a short last block), 64, in the
  // coder's block-major layout (blocks 64 apart): against the 8-column
  // scalar kernel and quantise_row_short applied block by block, exactly
  // (outputs, block tops, the error sum's bits).
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> expo(-12, 12);
  const double max_u = std::ldexp(1.0, coding::kMaxPlanes);
  for (RowKernel k : {RowKernel::kScalar, RowKernel::kSse41, RowKernel::kAvx2}) {
    const QuantiseRow row = quantise_row_kernel(k);
    if (!row) {
      WARN("kernel " << static_cast<int>(k) << " not available here");
      continue;
    }
    for (int n : {4, 8, 12, 64}) {
      const int blocks = (n + 7) / 8;
      for (int trial = 0; trial < 200; ++trial) {
        std::vector<float> c(n);
        for (float& v : c) v = static_cast<float>((rng() & 1 ? 1 : -1) * std::exp2(expo(rng)));
        const float c_scale = static_cast<float>(std::exp2(expo(rng) / 4));
        const double inv = std::exp2(expo(rng) / 2);
        std::vector<double> absu[2];
        std::vector<uint32_t> mag[2];
        std::vector<uint8_t> top[2], block_top[2];
        std::vector<uint16_t> flags[2];
        double error[2] = {3.0, 3.0};
        bool ok[2] = {true, true};
        for (int s = 0; s < 2; ++s) {
          absu[s].assign(64 * blocks, -1.0);
          mag[s].assign(64 * blocks, 7);
          top[s].assign(64 * blocks, 9);
          block_top[s].assign(blocks, static_cast<uint8_t>(trial % 5));
          flags[s].assign(n, coding::kSig);
        }
        const uint32_t any = row(c.data(), n, c_scale, inv, max_u, 64, absu[0].data(), mag[0].data(), top[0].data(),
                                 flags[0].data(), block_top[0].data(), error[0], ok[0]);
        uint32_t want_any = 0;
        for (int b = 0; b < blocks; ++b) {
          const int w = std::min(8, n - 8 * b);
          double e = 0;
          const size_t at = 64 * static_cast<size_t>(b);
          const uint32_t a =
              w == 8 ? quantise_row8_kernel(RowKernel::kScalar)(&c[8 * b], c_scale, inv, max_u, &absu[1][at],
                                                                 &mag[1][at], &top[1][at], &flags[1][8 * b], e, ok[1])
                     : quantise_row_short(&c[8 * b], w, c_scale, inv, max_u, &absu[1][at], &mag[1][at], &top[1][at],
                                          &flags[1][8 * b], e, ok[1]);
          error[1] += e;
          want_any |= a;
          block_top[1][b] = std::max<uint8_t>(block_top[1][b], static_cast<uint8_t>(std::bit_width(a)));
        }
        INFO("kernel " << static_cast<int>(k) << " n " << n << " trial " << trial);
        REQUIRE(any == want_any);
        REQUIRE(ok[0] == ok[1]);
        REQUIRE(absu[0] == absu[1]);  // (the unused tail of a block left as it was)
        REQUIRE(mag[0] == mag[1]);
        REQUIRE(top[0] == top[1]);
        REQUIRE(flags[0] == flags[1]);
        REQUIRE(block_top[0] == block_top[1]);
        REQUIRE(std::bit_cast<uint64_t>(error[0]) == std::bit_cast<uint64_t>(error[1]));
      }
    }
  }
}
