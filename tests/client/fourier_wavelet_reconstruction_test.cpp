#include <catch2/catch.hpp>

#include <cmath>
#include <complex>
#include <cstdio>
#include <random>
#include <vector>

#include "client/fourier_wavelet_reconstruction.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/half_spectrum.h"
#include "common/wavelet_filters.h"
#include "server/fourier_wavelet_decomposition.h"

using namespace fwvr;

namespace {

const std::vector<Wavelet> kAll = {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97};

// A_0 = r2c of a random real image, uniform in [-1, 1]: Hermitian-consistent.
HalfSpectrum random_spectrum(int M, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> uni(-1.f, 1.f);
  AlignedVector<float> img(static_cast<size_t>(M) * M);
  for (float& p : img) p = uni(rng);
  HalfSpectrum s(M);
  FftPlan::r2c_3d(1, M, M, FftEffort::kEstimate).execute_r2c(img.data(), s.data());
  return s;
}

double max_abs(const HalfSpectrum& a) {
  double m = 0;
  for (size_t i = 0; i < a.count(); ++i) m = std::max(m, double(std::abs(a.data()[i])));
  return m;
}

double max_abs_diff(const HalfSpectrum& a, const HalfSpectrum& b) {
  REQUIRE(a.size() == b.size());
  double m = 0;
  for (size_t i = 0; i < a.count(); ++i) m = std::max(m, double(std::abs(a.data()[i] - b.data()[i])));
  return m;
}

// Pyramidal reconstruction of stage s: the details of levels <= J - s set to zero.
HalfSpectrum pyramidal_stage(WaveletBands bands, const FilterBank& bank, int stage) {
  for (int j = 1; j <= bands.levels - stage; ++j)
    for (HalfSpectrum& d : bands.details[j - 1]) d.fill_zero();
  return reconstruct_pyramidal(bands, bank);
}

}  // namespace

TEST_CASE("FWR(FWD(x)) = x for every wavelet and every allowed J", "[fwr]") {
  // Tolerance: float filter tables (PR defect <= 2e-6 per level, relative) and
  // float products; measured worst ~1e-6 of max |A_0|. 1e-5 relative leaves
  // room for J = 7, and is 100x below any structural error (a wrong filter or
  // a missing conj gives O(1)).
  double worst_all = 0;
  for (Wavelet w : kAll)
    for (int M : {64, 128, 256}) {
      const FilterBank bank = make_filter_bank(w, M);
      const HalfSpectrum a0 = random_spectrum(M, 100 + M);
      const double scale = max_abs(a0);
      for (int J = 0; J <= max_levels(w, M); ++J) {
        INFO(wavelet_name(w) << " M = " << M << " J = " << J);
        const WaveletBands bands = fourier_wavelet_decompose(a0, bank, J);
        const double err = max_abs_diff(reconstruct_pyramidal(bands, bank), a0) / scale;
        worst_all = std::max(worst_all, err);
        CHECK(err < 1e-5);
      }
    }
  std::printf("[measured] FWR(FWD(x)) worst relative error over all wavelets, M, J: %.3g\n", worst_all);
}

TEST_CASE("Nonpyramidal reconstruction equals pyramidal at every stage", "[fwr]") {
  // Same arithmetic in a different order (products of the same float filter
  // values), so agreement to float rounding: 1e-5 of max |A_0|.
  for (Wavelet w : kAll)
    for (int M : {64, 128, 256}) {
      const int J = std::min(3, max_levels(w, M));
      if (J < 1) continue;
      INFO(wavelet_name(w) << " M = " << M << " J = " << J);
      const FilterBank bank = make_filter_bank(w, M);
      const HalfSpectrum a0 = random_spectrum(M, 7 + M);
      const double scale = max_abs(a0);
      const WaveletBands bands = fourier_wavelet_decompose(a0, bank, J);
      const NonpyramidalReconstructor rec(bank, J);
      HalfSpectrum acc(M);
      rec.add(acc, J, BandKind::kApproximation, bands.approximation);
      CHECK(max_abs_diff(acc, pyramidal_stage(bands, bank, 0)) / scale < 1e-5);
      for (int s = 1; s <= J; ++s) {
        const int j = J - s + 1;
        for (int d = 0; d < 3; ++d) rec.add(acc, j, static_cast<BandKind>(d + 1), bands.details[j - 1][d]);
        CHECK(max_abs_diff(acc, pyramidal_stage(bands, bank, s)) / scale < 1e-5);
      }
      CHECK(max_abs_diff(acc, a0) / scale < 1e-5);
    }
}

TEST_CASE("Band contributions have the spectral support they should", "[fwr]") {
  const int M = 256;
  for (Wavelet w : kAll) {
    const int J = std::min(3, max_levels(w, M));
    INFO(wavelet_name(w));
    const FilterBank bank = make_filter_bank(w, M);
    const NonpyramidalReconstructor rec(bank, J);
    for (int j = 1; j <= J; ++j) {
      const auto& phi = rec.phi(j);
      const auto& psi = rec.psi(j);
      // Every wavelet has H(pi) = 0, so Phi_j vanishes wherever 2^i k = M/2
      // mod M for some i < j: at k = m M/2^j with m not a multiple of 2^j.
      // Phi_j(0) = 2^(j/2) (H(0) = sqrt2), Psi_j(0) = 0 (G(0) = 0), and Psi_j
      // vanishes at k = 0 mod M/2^(j-1) (G(0) = 0 on the last factor).
      // Tolerance: H_M[M/2] in float is a rounded sum of exact cancellations, ~1e-7.
      CHECK(std::abs(phi[0] - cfloat(std::pow(2.f, 0.5f * j))) < 1e-5);
      for (int m = 1; m < (1 << j); ++m) CHECK(std::abs(phi[m * (M >> j)]) < 1e-6);
      for (int m = 0; m < (1 << (j - 1)); ++m) CHECK(std::abs(psi[m * (M >> (j - 1))]) < 1e-6);
      if (w == Wavelet::kHaar) {
        // Closed form: Phi_j[k] = 2^(-j/2) sum_{n < 2^j} exp(-2 pi i k n / M)
        // (the DFT of a box of 2^j samples); Psi_j = Phi_{j-1}[k] (1 - e^{-2 pi i 2^(j-1) k/M})/sqrt2.
        // Float tables, products of <= 3 factors: 1e-5.
        for (int k = 0; k < M; ++k) {
          std::complex<double> box = 0;
          for (int n = 0; n < (1 << j); ++n) box += std::polar(1.0, -2 * M_PI * k * n / M);
          box *= std::pow(2.0, -0.5 * j);
          CHECK(std::abs(std::complex<double>(phi[k]) - box) < 1e-5);
          const std::complex<double> g = (1.0 - std::polar(1.0, -2 * M_PI * double((1LL << (j - 1)) * k % M) / M)) / M_SQRT2;
          CHECK(std::abs(std::complex<double>(psi[k]) - std::complex<double>(rec.phi(j - 1)[k]) * g) < 1e-5);
        }
      }
    }
    // An actual contribution: a random level-J approximation added at full
    // resolution is zero (to float rounding of O(1) values) on the columns and
    // rows where Phi_J vanishes; a D1 band of level 1 is zero on column k1 = 0
    // and a D2 band on row k2 = 0 (zero response at DC along the high-pass axis).
    const HalfSpectrum band = random_spectrum(M >> J, 5);
    const double bmax = max_abs(band);
    HalfSpectrum acc(M);
    rec.add(acc, J, BandKind::kApproximation, band);
    const int step = M >> J;
    for (int m = 1; m <= (1 << J) / 2; ++m)
      for (int k2 = 0; k2 < M; ++k2) CHECK(std::abs(acc(m * step, k2)) < 1e-5 * bmax);
    CHECK(std::abs(acc(0, 0)) > 0.1 * std::abs(band(0, 0)));
    const HalfSpectrum d = random_spectrum(M / 2, 6);
    HalfSpectrum acc1(M), acc2(M);
    rec.add(acc1, 1, BandKind::kDetail1, d);
    rec.add(acc2, 1, BandKind::kDetail2, d);
    for (int k2 = 0; k2 < M; ++k2) CHECK(std::abs(acc1(0, k2)) < 1e-5 * max_abs(d));
    for (int k1 = 0; k1 <= M / 2; ++k1) CHECK(std::abs(acc2(k1, 0)) < 1e-5 * max_abs(d));
    CHECK(max_abs(acc1) > 0.1 * max_abs(d));
  }
}

TEST_CASE("Reconstruction refuses bands that do not fit", "[fwr]") {
  const int M = 64;
  const FilterBank bank = make_filter_bank(Wavelet::kHaar, M);
  const NonpyramidalReconstructor rec(bank, 2);
  HalfSpectrum acc(M);
  CHECK_THROWS_AS(rec.add(acc, 1, BandKind::kApproximation, HalfSpectrum(32)), Error);  // approximation not of level J
  CHECK_THROWS_AS(rec.add(acc, 3, BandKind::kDetail1, HalfSpectrum(8)), Error);         // level > J
  CHECK_THROWS_AS(rec.add(acc, 0, BandKind::kDetail1, HalfSpectrum(64)), Error);        // level < 1
  CHECK_THROWS_AS(rec.add(acc, 2, BandKind::kDetail2, HalfSpectrum(32)), Error);        // wrong size
  HalfSpectrum wrong_acc(32);
  CHECK_THROWS_AS(rec.add(wrong_acc, 2, BandKind::kDetail2, HalfSpectrum(16)), Error);
  CHECK_THROWS_AS(NonpyramidalReconstructor(make_filter_bank(Wavelet::kSpline2, 256), 4), Error);
  WaveletBands bad = fourier_wavelet_decompose(random_spectrum(M, 1), bank, 2);
  bad.details[0][1] = HalfSpectrum(16);
  CHECK_THROWS_AS(reconstruct_pyramidal(bad, bank), Error);
}
