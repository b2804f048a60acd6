#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <atomic>
#include <random>
#include <thread>
#include <vector>

#include "common/error.h"
#include "common/fft.h"
#include "common/half_spectrum.h"
#include "common/image_synthesis.h"

using namespace fwvr;

TEST_CASE("next_fast_size picks even 7-smooth lengths", "[fft]") {
  CHECK(next_fast_size(256) == 256);
  CHECK(next_fast_size(307) == 320);  // 308, 310, ..., 318 all have a prime factor > 7
  CHECK(next_fast_size(614) == 630);  // 614 = 2 * 307 is slow; 630 = 2 * 3^2 * 5 * 7
  CHECK(next_fast_size(1) == 2);
  for (int n = 2; n < 2000; n += 37) {
    int m = next_fast_size(n), r = m;
    CHECK(m >= n);
    CHECK(m % 2 == 0);
    for (int p : {2, 3, 5, 7})
      while (r % p == 0) r /= p;
    CHECK(r == 1);
  }
}

TEST_CASE("c2r synthesis against a direct inverse DFT", "[fft]") {
  // A random Hermitian half array; the image from ImageSynthesiser must equal
  // (1/L^2) sum_k X[k] exp(+2 pi i k.x / L) over the full array, computed
  // directly in double. Tolerance: float FFT rounding, ~1e-6 relative to the
  // largest coefficient times log2(L).
  const int L = 12;
  HalfSpectrum x(L);
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> uni(-1.f, 1.f);
  for (int k2 = 0; k2 < L; ++k2)
    for (int k1 = 0; k1 <= L / 2; ++k1) x(k1, k2) = {uni(rng), uni(rng)};
  // Make the self-conjugate columns (k1 = 0, L/2) Hermitian, as a real image requires.
  for (int k1 : {0, L / 2})
    for (int k2 = 0; k2 < L; ++k2) {
      const int m2 = (L - k2) % L;
      if (m2 < k2) continue;
      if (m2 == k2) x(k1, k2).imag(0.f);
      else x(k1, m2) = std::conj(x(k1, k2));
    }
  ImageSynthesiser synth(L);
  Image img = synth.synthesise(x);
  for (int r = 0; r < L; ++r)
    for (int c = 0; c < L; ++c) {
      std::complex<double> s = 0;
      for (int k2 = 0; k2 < L; ++k2)
        for (int k1 = 0; k1 < L; ++k1) {
          const double ph = 2 * M_PI * (double(k1) * c + double(k2) * r) / L;
          s += std::complex<double>(x.full(k1, k2)) * std::polar(1.0, ph);
        }
      CHECK(img.at(c, r) == Approx(s.real() / (L * L)).margin(1e-6));
    }
}

TEST_CASE("FftPlan is movable and plans from several threads", "[fft]") {
  FftPlan a = FftPlan::c2r_2d(16, 16, FftEffort::kEstimate);
  FftPlan b = std::move(a);
  CHECK(!a);
  CHECK(b);
  // Catch2 assertions are not thread-safe: count successes, check after join.
  std::atomic<int> made{0};
  std::vector<std::thread> ts;
  for (int t = 0; t < 4; ++t)
    ts.emplace_back([&made] {
      for (int i = 0; i < 20; ++i) {
        FftPlan p = FftPlan::c2r_2d(8 + 2 * i, 8 + 2 * i, FftEffort::kEstimate);
        if (p) ++made;
      }
    });
  for (auto& t : ts) t.join();
  CHECK(made == 80);
}

TEST_CASE("c2c_1d_many then c2r_1d_many: the 2-D c2r, the same floats where c2r_2d_is_split", "[fft]") {
  // The band encoder's split c2r (server/band_encoder.cpp): the columns out
  // of place from an input that must be kept, then the rows. Where FFTW's
  // 2-D plan is made of exactly these two (c2r_2d_is_split), the output
  // must be bitwise the 2-D plan's; elsewhere (other solvers) within float
  // rounding (1e-5 of the largest value, L^2 unit inputs summed).
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> uni(-1.f, 1.f);
  int split = 0;
  for (int L : {4, 8, 12, 16, 32, 64, 128, 256}) {
    INFO("L = " << L);
    const int h = L / 2 + 1;
    AlignedVector<cfloat> x(static_cast<size_t>(L) * h), copy, mid(x.size());
    for (cfloat& v : x) v = {uni(rng), uni(rng)};
    copy = x;
    AlignedVector<float> whole_out(static_cast<size_t>(L) * L), split_out(whole_out.size());
    const FftPlan whole = FftPlan::c2r_2d(L, L, FftEffort::kEstimate);
    const FftPlan columns = FftPlan::c2c_1d_many(L, h, h, 1, +1, FftEffort::kEstimate);
    const FftPlan rows = FftPlan::c2r_1d_many(L, L, h, L, FftEffort::kEstimate);
    REQUIRE(fftw_simd_aligned(x.data()));
    columns.execute_c2c(x.data(), mid.data());
    CHECK(std::memcmp(x.data(), copy.data(), x.size() * sizeof(cfloat)) == 0);  // input kept
    rows.execute_c2r(mid.data(), split_out.data());
    whole.execute_c2r(copy.data(), whole_out.data());
    CHECK(whole.description().rfind("(rdft2", 0) == 0);
    if (c2r_2d_is_split(whole, columns, rows)) {
      ++split;
      CHECK(std::memcmp(whole_out.data(), split_out.data(), whole_out.size() * sizeof(float)) == 0);
    } else {
      for (size_t i = 0; i < whole_out.size(); ++i) CHECK(split_out[i] == Approx(whole_out[i]).margin(1e-5 * L * L));
    }
  }
  CHECK(split > 0);  // FFTW's estimate plans are these two for the band encoder's small bands
}

TEST_CASE("c2c_1d_many and c2r_1d_many refuse sizes and strides out of range", "[fft]") {
  CHECK_THROWS_AS(FftPlan::c2c_1d_many(0, 4, 1, 1, -1, FftEffort::kEstimate), Error);
  CHECK_THROWS_AS(FftPlan::c2c_1d_many(8, 4, 0, 8, -1, FftEffort::kEstimate), Error);
  CHECK_THROWS_AS(FftPlan::c2r_1d_many(8, 4, 4, 8, FftEffort::kEstimate), Error);  // a row holds n/2 + 1 = 5
  CHECK_THROWS_AS(FftPlan::c2r_1d_many(8, 4, 5, 7, FftEffort::kEstimate), Error);
  CHECK(FftPlan().description().empty());  // no plan, no description
}
