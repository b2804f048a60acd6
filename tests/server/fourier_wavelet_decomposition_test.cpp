#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "common/error.h"
#include "common/fft.h"
#include "common/half_spectrum.h"
#include "common/image_synthesis.h"
#include "common/wavelet_filters.h"
#include "server/fourier_wavelet_decomposition.h"

using namespace fwvr;

namespace {

// Random real image (uniform in [-1, 1]) and its r2c spectrum A_0.
struct TestImage {
  Image img;
  HalfSpectrum spectrum;
};

TestImage random_image(int M, unsigned seed) {
  TestImage t{Image(M, M), HalfSpectrum(M)};
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> uni(-1.f, 1.f);
  for (float& p : t.img.pixels) p = uni(rng);
  FftPlan plan = FftPlan::r2c_3d(1, M, M, FftEffort::kEstimate);
  AlignedVector<float> in(t.img.pixels.begin(), t.img.pixels.end());
  plan.execute_r2c(in.data(), t.spectrum.data());
  return t;
}

// Periodic analysis in the spatial domain (the convention of
// common/wavelet_filters.h): out[r][c] = sum_{m1, m2} f1[m1] f2[m2] x[2r + m2][2c + m1],
// indices mod the input size, f1 along columns (u), f2 along rows (v).
Image analyse_spatial(const Image& x, const Filter1D& f1, const Filter1D& f2) {
  const int L = x.width, lh = L / 2;
  Image out(lh, lh);
  for (int r = 0; r < lh; ++r)
    for (int c = 0; c < lh; ++c) {
      double s = 0;
      for (size_t i2 = 0; i2 < f2.taps.size(); ++i2) {
        const int row = (((2 * r + f2.first + static_cast<int>(i2)) % L) + L) % L;
        for (size_t i1 = 0; i1 < f1.taps.size(); ++i1) {
          const int col = (((2 * c + f1.first + static_cast<int>(i1)) % L) + L) % L;
          s += f1.taps[i1] * f2.taps[i2] * x.at(col, row);
        }
      }
      out.at(c, r) = static_cast<float>(s);
    }
  return out;
}

double max_abs_diff(const Image& a, const Image& b) {
  double d = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) d = std::max(d, std::abs(double(a.pixels[i]) - b.pixels[i]));
  return d;
}

}  // namespace

TEST_CASE("FWD equals spatial filter-and-downsample with the time-domain taps", "[fwd]") {
  // Haar and cdf97: their finite taps exactly. Spline2: its exact duals
  // truncated to 201 taps (tail < 0.52^100 ~ 1e-29; taps longer than the
  // image wrap, which is the periodisation the M-point DFT table stands for).
  // Two levels, so the level-1 filters (finest tables sampled every 2) are
  // checked too. Tolerance: float spectra and FFTs of O(1) data, errors
  // ~1e-6 per level relative to max |pixel| ~ 3; 2e-5 absolute.
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kCdf97, Wavelet::kSpline2}) {
    const int M = w == Wavelet::kSpline2 ? 128 : 64;
    const int J = 2;
    INFO(wavelet_name(w) << " M = " << M);
    const TestImage t = random_image(M, 11);
    const FilterBank bank = make_filter_bank(w, M);
    const WaveletBands bands = fourier_wavelet_decompose(t.spectrum, bank, J);
    const FilterTaps taps = filter_taps(w, 201);
    Image a = t.img;
    double worst = 0;
    for (int j = 1; j <= J; ++j) {
      const int L = M >> j;
      ImageSynthesiser synth(L);
      const Image d1 = analyse_spatial(a, taps.g_dual, taps.h_dual);
      const Image d2 = analyse_spatial(a, taps.h_dual, taps.g_dual);
      const Image d3 = analyse_spatial(a, taps.g_dual, taps.g_dual);
      a = analyse_spatial(a, taps.h_dual, taps.h_dual);
      const auto& d = bands.details[j - 1];
      worst = std::max({worst, max_abs_diff(synth.synthesise(d[0]), d1), max_abs_diff(synth.synthesise(d[1]), d2),
                        max_abs_diff(synth.synthesise(d[2]), d3)});
      if (j == J) worst = std::max(worst, max_abs_diff(synth.synthesise(bands.approximation), a));
    }
    std::printf("[measured] %s FWD vs spatial analysis (M = %d, J = 2): max |diff| = %.3g\n", wavelet_name(w).c_str(),
                M, worst);
    CHECK(worst < 2e-5);
  }
}

TEST_CASE("FWD output sizes, level-0 identity and the D quadrant average", "[fwd]") {
  const int M = 128;  // cdf97 allows J = 3 from M = 4 R_3 = 128
  const TestImage t = random_image(M, 3);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  const WaveletBands b = fourier_wavelet_decompose(t.spectrum, bank, 3);
  CHECK(b.levels == 3);
  CHECK(b.size == M);
  CHECK(b.approximation.size() == M / 8);
  REQUIRE(b.details.size() == 3);
  for (int j = 1; j <= 3; ++j)
    for (const HalfSpectrum& d : b.details[j - 1]) CHECK(d.size() == (M >> j));
  const WaveletBands b0 = fourier_wavelet_decompose(t.spectrum, bank, 0);
  CHECK(b0.details.empty());
  CHECK(std::equal(b0.approximation.data(), b0.approximation.data() + b0.approximation.count(), t.spectrum.data()));
  // A_1 at (k1, k2) directly from the definition with the full array:
  // 1/4 sum_{a,b} conj(H~[k1 + a M/2] H~[k2 + b M/2]) A_0[k1 + a M/2, k2 + b M/2].
  // Tolerance: four float products of O(|A_0|) values, |A_0| <= ~100: 1e-4.
  const WaveletBands b1 = fourier_wavelet_decompose(t.spectrum, bank, 1);
  double worst = 0;
  for (int k2 = 0; k2 < M / 2; ++k2)
    for (int k1 = 0; k1 <= M / 4; ++k1) {
      std::complex<double> s = 0;
      for (int a = 0; a < 2; ++a)
        for (int bb = 0; bb < 2; ++bb) {
          const int c = k1 + a * M / 2, r = k2 + bb * M / 2;
          s += std::conj(std::complex<double>(bank.h_dual[c]) * std::complex<double>(bank.g_dual[r])) *
               std::complex<double>(t.spectrum.full(c, r));
        }
      worst = std::max(worst, std::abs(s / 4.0 - std::complex<double>(b1.details[0][1](k1, k2))));
    }
  CHECK(worst < 1e-4);
}

TEST_CASE("FWD refuses bad input", "[fwd]") {
  const FilterBank bank = make_filter_bank(Wavelet::kSpline2, 64);
  const TestImage t = random_image(64, 1);
  CHECK_THROWS_AS(fourier_wavelet_decompose(t.spectrum, bank, 2), Error);  // spline2 at 64: J <= 1
  CHECK_THROWS_AS(fourier_wavelet_decompose(t.spectrum, bank, -1), Error);
  const TestImage small = random_image(32, 1);
  CHECK_THROWS_AS(fourier_wavelet_decompose(small.spectrum, bank, 0), Error);  // size mismatch
}
