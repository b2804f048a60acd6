#include <catch2/catch.hpp>

#include <cmath>
#include <atomic>
#include <random>
#include <thread>
#include <vector>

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
