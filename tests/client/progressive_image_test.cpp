#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <random>

#include "client/fourier_wavelet_reconstruction.h"
#include "client/progressive_image.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/image_synthesis.h"
#include "common/wavelet_filters.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/quantiser.h"

using namespace fwvr;

namespace {

// A positive, smooth-with-edges picture (blobs and a slab) plus a little noise,
// so every band is populated and A_0 has a large DC like a real projection.
HalfSpectrum test_spectrum(int M, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> uni(-0.5f, 0.5f);
  AlignedVector<float> img(static_cast<size_t>(M) * M);
  for (int r = 0; r < M; ++r)
    for (int c = 0; c < M; ++c) {
      const double x = (c - M / 2.0) / M, y = (r - M / 2.0) / M;
      double v = 30.0 * std::exp(-(x * x + y * y) / 0.05);
      v += (std::abs(x) < 0.3 && std::abs(y - 0.1) < 0.05) ? 10.0 : 0.0;
      img[static_cast<size_t>(r) * M + c] = static_cast<float>(v) + uni(rng);
    }
  HalfSpectrum s(M);
  FftPlan::r2c_3d(1, M, M, FftEffort::kEstimate).execute_r2c(img.data(), s.data());
  return s;
}

HalfSpectrum pyramidal_stage(WaveletBands bands, const FilterBank& bank, int stage) {
  for (int j = 1; j <= bands.levels - stage; ++j)
    for (HalfSpectrum& d : bands.details[j - 1]) d.fill_zero();
  return reconstruct_pyramidal(bands, bank);
}

double max_abs(const Image& a) {
  double m = 0;
  for (float p : a.pixels) m = std::max(m, double(std::abs(p)));
  return m;
}

double max_abs_diff(const Image& a, const Image& b) {
  double m = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) m = std::max(m, std::abs(double(a.pixels[i]) - b.pixels[i]));
  return m;
}

// (1/M) sum_{k in [0, M)} |F[k]|: a unit-magnitude error at every frequency,
// times F1[k1] F2[k2], gives a pixel error at most l1(F1) l1(F2) after
// c2r / M^2 (triangle inequality on the inverse DFT).
double l1(const std::vector<cfloat>& f) {
  double s = 0;
  for (cfloat v : f) s += std::abs(v);
  return s / f.size();
}

}  // namespace

TEST_CASE("Progressive stages equal pyramidal partial reconstructions", "[progressive]") {
  // Nonpyramidal and pyramidal do the same products in a different order:
  // float rounding, 1e-5 of the image maximum (pixels ~40).
  const int M = 128;
  const HalfSpectrum a0 = test_spectrum(M, 1);
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kCdf97, Wavelet::kSpline2}) {
    const int J = std::min(3, max_levels(w, M));
    INFO(wavelet_name(w) << " J = " << J);
    const FilterBank bank = make_filter_bank(w, M);
    const WaveletBands bands = fourier_wavelet_decompose(a0, bank, J);
    ProgressiveImage view(bank, J);
    ImageSynthesiser synth(M);
    CHECK(view.stage() == -1);
    view.add(J, BandKind::kApproximation, bands.approximation);
    CHECK(view.stage() == 0);
    CHECK(view.finest_complete_level() == J + 1);
    Image expected = synth.synthesise(pyramidal_stage(bands, bank, 0));
    const double peak = max_abs(expected);
    CHECK(max_abs_diff(view.image(), expected) < 1e-5 * peak);
    for (int s = 1; s <= J; ++s) {
      const int j = J - s + 1;
      // D3, D1, D2: any order within a level.
      for (int d : {3, 1, 2}) {
        CHECK(view.stage() == s - 1);
        view.add(j, static_cast<BandKind>(d), bands.details[j - 1][d - 1]);
      }
      CHECK(view.stage() == s);
      CHECK(view.finest_complete_level() == j);
      expected = synth.synthesise(pyramidal_stage(bands, bank, s));
      CHECK(max_abs_diff(view.image(), expected) < 1e-5 * peak);
    }
    CHECK(max_abs_diff(view.image(), synth.synthesise(a0)) < 1e-5 * peak);
  }
}

TEST_CASE("Quantised stream: final image within the derived quantisation bound", "[progressive]") {
  // Bound. A band B of level j quantised with step s_B has per-component error
  // <= 0.502 s_B (common/quantised_band.h), so |error| <= 0.502 sqrt2 s_B per
  // complex value. Its contribution error at (k1, k2) is e[k mod L_j] F1[k1] F2[k2]
  // (read through Hermitian symmetry, which preserves magnitudes), and the
  // pixel error of c2r / M^2 is at most (1/M^2) sum over the full M x M array
  // of |E| (FFTW's c2r weighs the stored half so that this holds):
  //   |pixel error| <= sum_B 0.502 sqrt2 s_B l1(F1) l1(F2),  l1(F) = (1/M) sum_k |F[k]|.
  // Plus the float rounding of both pipelines, 1e-5 of the peak (as above).
  const int M = 256, J = 3;
  const HalfSpectrum a0 = test_spectrum(M, 2);
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kCdf97, Wavelet::kSpline2}) {
    INFO(wavelet_name(w));
    const FilterBank bank = make_filter_bank(w, M);
    const WaveletBands bands = fourier_wavelet_decompose(a0, bank, J);
    const NonpyramidalReconstructor rec(bank, J);
    ProgressiveImage view(bank, J);
    double bound = 0;
    auto send = [&](const HalfSpectrum& b, int level, BandKind kind) {
      const QuantisedBand q = quantise_band(b, level, kind);
      const bool high_u = kind == BandKind::kDetail1 || kind == BandKind::kDetail3;
      const bool high_v = kind == BandKind::kDetail2 || kind == BandKind::kDetail3;
      bound += 0.502 * std::sqrt(2.0) * q.scale * l1(high_u ? rec.psi(level) : rec.phi(level)) *
               l1(high_v ? rec.psi(level) : rec.phi(level));
      view.add(q);
    };
    send(bands.approximation, J, BandKind::kApproximation);
    for (int j = J; j >= 1; --j)
      for (int d = 1; d <= 3; ++d) send(bands.details[j - 1][d - 1], j, static_cast<BandKind>(d));
    ImageSynthesiser synth(M);
    const Image exact = synth.synthesise(a0);
    const double peak = max_abs(exact);
    const double err = max_abs_diff(view.image(), exact);
    std::printf("[measured] %s M=%d J=%d quantised stream: max pixel error %.3g (%.3g of peak %.3g), derived bound %.3g\n",
                wavelet_name(w).c_str(), M, J, err, err / peak, peak, bound);
    CHECK(err <= bound + 1e-5 * peak);
    CHECK(err / peak < 1e-3);  // the paper's "about 1e-4 relative"
  }
}

TEST_CASE("Progressive image accepts any order and refuses bands that do not belong", "[progressive]") {
  const int M = 64, J = 2;
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  const HalfSpectrum a0 = test_spectrum(M, 3);
  const WaveletBands bands = fourier_wavelet_decompose(a0, bank, J);
  ProgressiveImage view(bank, J);
  // Details before the approximation are fine: the accumulator is a sum.
  view.add(1, BandKind::kDetail2, bands.details[0][1]);
  CHECK(!view.has_approximation());
  CHECK(view.stage() == -1);
  CHECK(view.has_band(1, BandKind::kDetail2));
  CHECK_THROWS_AS(view.add(1, BandKind::kDetail2, bands.details[0][1]), Error);      // duplicate
  CHECK_THROWS_AS(view.add(1, BandKind::kApproximation, bands.details[0][0]), Error); // approximation not of level J
  CHECK_THROWS_AS(view.add(3, BandKind::kDetail1, HalfSpectrum(8)), Error);           // level out of range
  CHECK_THROWS_AS(view.add(0, BandKind::kDetail1, HalfSpectrum(64)), Error);
  CHECK_THROWS_AS(view.add(2, BandKind::kDetail1, HalfSpectrum(32)), Error);          // wrong size for level 2
  QuantisedBand q = quantise_band(bands.details[1][0], 2, BandKind::kDetail1);
  q.values.resize(10);
  CHECK_THROWS_AS(view.add(q), Error);  // inconsistent network band
  CHECK(!view.has_band(2, BandKind::kDetail1));
  for (int j = 2; j >= 1; --j)
    for (int d = 1; d <= 3; ++d)
      if (!view.has_band(j, static_cast<BandKind>(d))) view.add(j, static_cast<BandKind>(d), bands.details[j - 1][d - 1]);
  CHECK(view.finest_complete_level() == 1);
  CHECK(view.stage() == -1);
  view.add(J, BandKind::kApproximation, bands.approximation);
  CHECK(view.stage() == J);
  CHECK_THROWS_AS(view.add(J, BandKind::kApproximation, bands.approximation), Error);
  ImageSynthesiser synth(M);
  const Image exact = synth.synthesise(a0);
  CHECK(max_abs_diff(view.image(), exact) < 1e-5 * max_abs(exact));
  view.reset();
  CHECK(view.stage() == -1);
  CHECK(view.finest_complete_level() == J + 1);
  CHECK(max_abs(view.image()) == 0.0);
  CHECK_THROWS_AS(ProgressiveImage(bank, 0), Error);
  CHECK_THROWS_AS(ProgressiveImage(bank, 9), Error);
}
