#include <catch2/catch.hpp>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "common/error.h"
#include "render/image_metrics.h"

using namespace fwvr;

namespace {
Image random_image(int w, int h, unsigned seed, float lo, float hi) {
  Image img(w, h);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> uni(lo, hi);
  for (float& p : img.pixels) p = uni(rng);
  return img;
}
}  // namespace

TEST_CASE("metrics of a constant offset on a ramp", "[image_metrics]") {
  Image ref(10, 5), a(10, 5);
  for (std::size_t i = 0; i < ref.pixels.size(); ++i) {
    ref.pixels[i] = static_cast<float>(i);  // 0 .. 49, range 49
    a.pixels[i] = static_cast<float>(i) + 0.5f;
  }
  const ImageErrors e = compare_images(a, ref);
  CHECK(e.count == 50);
  CHECK(e.rms == 0.5);
  CHECK(e.max_abs == 0.5);
  CHECK(e.range == 49.0);
  CHECK(e.nrmse == Approx(0.5 / 49.0).epsilon(1e-12));
  CHECK(e.psnr_db == Approx(20.0 * std::log10(49.0 / 0.5)).epsilon(1e-12));
  CHECK(nrmse(a, ref) == e.nrmse);
  CHECK(psnr(a, ref) == e.psnr_db);
  CHECK(max_abs_error(a, ref) == e.max_abs);
}

TEST_CASE("metrics against a brute-force long double computation", "[image_metrics]") {
  // Tolerance: the implementation sums in double, the check in long double;
  // for 12k pixels of O(1) the relative difference stays far below 1e-12.
  const Image ref = random_image(123, 97, 1, -2.f, 7.f);
  const Image a = random_image(123, 97, 2, -2.f, 7.f);
  std::vector<std::uint8_t> mask(ref.pixels.size());
  for (std::size_t i = 0; i < mask.size(); ++i) mask[i] = (i % 3 == 0) ? 1 : 0;
  for (bool masked : {false, true}) {
    long double sum = 0, lo = 1e30L, hi = -1e30L, mx = 0;
    std::size_t n = 0;
    for (std::size_t i = 0; i < ref.pixels.size(); ++i) {
      if (masked && !mask[i]) continue;
      const long double e = static_cast<long double>(a.pixels[i]) - ref.pixels[i];
      sum += e * e;
      mx = std::max(mx, std::fabs(e));
      lo = std::min<long double>(lo, ref.pixels[i]);
      hi = std::max<long double>(hi, ref.pixels[i]);
      ++n;
    }
    const long double rms = std::sqrt(sum / n);
    const ImageErrors e = masked ? compare_images(a, ref, mask) : compare_images(a, ref);
    CHECK(e.count == n);
    CHECK(e.rms == Approx(static_cast<double>(rms)).epsilon(1e-12));
    CHECK(e.max_abs == Approx(static_cast<double>(mx)).epsilon(1e-15));
    CHECK(e.range == Approx(static_cast<double>(hi - lo)).epsilon(1e-15));
    CHECK(e.nrmse == Approx(static_cast<double>(rms / (hi - lo))).epsilon(1e-12));
    CHECK(e.psnr_db == Approx(static_cast<double>(20 * std::log10((hi - lo) / rms))).epsilon(1e-12));
  }
}

TEST_CASE("the mask restricts both the error and the reference range", "[image_metrics]") {
  Image ref(4, 1), a(4, 1);
  ref.pixels = {0.f, 10.f, 20.f, 1000.f};
  a.pixels = {1.f, 10.f, 20.f, 0.f};  // the huge error sits outside the mask
  const std::vector<std::uint8_t> mask = {1, 1, 1, 0};
  const ImageErrors e = compare_images(a, ref, mask);
  CHECK(e.count == 3);
  CHECK(e.max_abs == 1.0);
  CHECK(e.range == 20.0);
  CHECK(e.rms == Approx(std::sqrt(1.0 / 3.0)));
}

TEST_CASE("metric edge cases", "[image_metrics]") {
  const Image ref = random_image(8, 8, 3, 0.f, 1.f);
  const ImageErrors same = compare_images(ref, ref);
  CHECK(same.rms == 0);
  CHECK(same.nrmse == 0);
  CHECK(same.psnr_db == std::numeric_limits<double>::infinity());

  Image flat(8, 8), off(8, 8);
  for (float& p : flat.pixels) p = 3.f;
  for (float& p : off.pixels) p = 4.f;
  const ImageErrors f = compare_images(off, flat);
  CHECK(f.range == 0);
  CHECK(f.nrmse == std::numeric_limits<double>::infinity());
  CHECK(f.psnr_db == -std::numeric_limits<double>::infinity());

  Image with_nan = ref;
  with_nan.pixels[5] = std::nanf("");
  const ImageErrors n = compare_images(with_nan, ref);
  CHECK(std::isnan(n.rms));
  CHECK(std::isnan(n.nrmse));
  CHECK(std::isnan(n.max_abs));
}

TEST_CASE("metric input errors", "[image_metrics][errors]") {
  const Image a(8, 8), b(8, 7), c(7, 8);
  CHECK_THROWS_AS(compare_images(a, b), Error);
  CHECK_THROWS_AS(compare_images(a, c), Error);
  const std::vector<std::uint8_t> short_mask(63, 1), none(64, 0);
  CHECK_THROWS_AS(compare_images(a, a, short_mask), Error);
  CHECK_THROWS_AS(compare_images(a, a, none), Error);
  Image broken(8, 8);
  broken.pixels.pop_back();
  CHECK_THROWS_AS(compare_images(broken, a), Error);
}
