#include <catch2/catch.hpp>

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "common/error.h"
#include "server/interpolation_kernel.h"

using namespace fwvr;

namespace {

std::vector<KernelSpec> all_kernels() {
  std::vector<KernelSpec> ks;
  for (const char* n : {"nearest", "linear", "cubic", "bspline", "kb4", "kb5", "kb6", "kb7", "kb8", "es4",
                        "es5", "es6", "es7", "es8"})
    ks.push_back(parse_kernel(n));
  return ks;
}

// Brute-force khat(t) = int k(q) cos(2 pi q t) dq by composite Simpson on
// 400000 intervals over [-W/2, W/2], with extra knots at every integer and
// half-integer so the piecewise kernels are integrated piece by piece.
double brute_transfer(const KernelSpec& k, double t) {
  const double half = 0.5 * k.width;
  const int pieces = 2 * k.width;  // pieces of length 1/2
  const int n = 20000;             // Simpson intervals per piece
  double sum = 0;
  for (int p = 0; p < pieces; ++p) {
    const double a = -half + 0.5 * p, h = 0.5 / n;
    // Evaluate just inside the piece so the endpoint value belongs to it.
    auto f = [&](double q) { return kernel_value(k, q) * std::cos(2 * std::numbers::pi * q * t); };
    double s = f(a + 1e-13) + f(a + 0.5 - 1e-13);
    for (int i = 1; i < n; ++i) s += (i % 2 ? 4 : 2) * f(a + i * h);
    sum += s * h / 3;
  }
  return sum;
}

}  // namespace

TEST_CASE("parse_kernel names, defaults and suffixes", "[kernel]") {
  CHECK(parse_kernel("nearest").width == 1);
  CHECK(parse_kernel("trilinear").type == KernelType::kTrilinear);
  CHECK(parse_kernel("tricubic").type == KernelType::kTricubic);
  CHECK_FALSE(parse_kernel("cubic").premultiply);
  CHECK(parse_kernel("cubic+pre").premultiply);
  CHECK(parse_kernel("kb6").premultiply);
  CHECK(parse_kernel("kb6").width == 6);
  CHECK_FALSE(parse_kernel("es8-pre").premultiply);
  CHECK(parse_kernel("es8-pre").type == KernelType::kExpSemicircle);
  for (const auto& n : kernel_names()) {
    const KernelSpec k = parse_kernel(n);
    for (const std::string suffix : {"", "+pre", "-pre"}) {
      const KernelSpec k2 = parse_kernel(n + suffix);
      const KernelSpec k3 = parse_kernel(kernel_name(k2));  // canonical name round trip
      CHECK(k3.type == k2.type);
      CHECK(k3.width == k2.width);
      CHECK(k3.premultiply == k2.premultiply);
      CHECK(k2.type == k.type);
    }
  }
  CHECK(kernel_name(parse_kernel("trilinear+pre")) == "linear+pre");
  CHECK(kernel_name(parse_kernel("kb4")) == "kb4");
  CHECK(kernel_name(parse_kernel("kb4-pre")) == "kb4-pre");
}

TEST_CASE("parse_kernel rejects unknown names", "[kernel][invalid]") {
  for (const char* bad : {"", "cubic2", "kb3", "kb9", "kb", "es10", "lanczos", "cubic+", "+pre",
                          "cubic+pre+pre", "CUBIC", "kb 4"})
    CHECK_THROWS_AS(parse_kernel(bad), Error);
  CHECK_THROWS_WITH(parse_kernel("lanczos"), Catch::Contains("lanczos") && Catch::Contains("kb4"));
  CHECK_THROWS_AS(check_kernel(KernelSpec{KernelType::kTricubic, 3, false}), Error);
  CHECK_THROWS_AS(check_kernel(KernelSpec{KernelType::kKaiserBessel, 9, true}), Error);
}

TEST_CASE("kernel values: support, unit integral, interpolation property", "[kernel]") {
  for (const auto& k : all_kernels()) {
    INFO(kernel_name(k));
    const double h = 0.5 * k.width;
    CHECK(kernel_value(k, h) == 0.0);
    CHECK(kernel_value(k, -h - 0.1) == 0.0);
    CHECK(kernel_value(k, 0.3) == kernel_value(k, -0.3));
    // khat(0) = integral = 1 by the normalisation; quadrature error of
    // brute_transfer is < 1e-10 (Simpson, h = 2.5e-5, smooth pieces).
    CHECK(kernel_transfer(k, 0.0) == Approx(1.0).epsilon(1e-12));
    CHECK(brute_transfer(k, 0.0) == Approx(1.0).epsilon(1e-9));
  }
  // The interpolating kernels: k(0) = 1, k(n) = 0, and partition of unity.
  for (const char* n : {"nearest", "linear", "cubic"}) {
    const KernelSpec k = parse_kernel(n);
    CHECK(kernel_value(k, 0.0) == 1.0);
    CHECK(kernel_value(k, 1.0) == 0.0);
    for (double d = 0.05; d < 1; d += 0.1) {
      double s = 0;
      for (int j = -4; j <= 4; ++j) s += kernel_value(k, d - j);
      CHECK(s == Approx(1.0).margin(1e-14));
    }
  }
  // B-spline on the grid: (1/6, 2/3, 1/6), the filter the prefilter inverts.
  const KernelSpec b = parse_kernel("bspline");
  CHECK(kernel_value(b, 0.0) == Approx(2.0 / 3.0));
  CHECK(kernel_value(b, 1.0) == Approx(1.0 / 6.0));
}

TEST_CASE("kernel_transfer against brute-force quadrature", "[kernel]") {
  // Tolerance 2e-9 absolute: the brute-force Simpson rule carries ~1e-10
  // (the ES edge has a square-root cusp of amplitude beta e^-beta < 1e-3,
  // Simpson on it errs ~ h^1.5 * 1e-3 ~ 1e-10), our Gauss-Legendre or closed
  // forms ~1e-14. A wrong normalisation, beta or sign fails by >> 1e-3.
  for (const auto& k : all_kernels())
    for (double t : {0.0, 0.1, 0.25, 0.4, 0.5, 0.6, 0.83, 1.0, 1.5, 2.7}) {
      INFO(kernel_name(k) << " t = " << t);
      CHECK(kernel_transfer(k, t) == Approx(brute_transfer(k, t)).margin(2e-9));
      CHECK(kernel_transfer(k, -t) == kernel_transfer(k, t));
    }
  // Closed forms: nearest sinc, linear sinc^2, bspline sinc^4.
  const double t = 0.37, s = std::sin(std::numbers::pi * t) / (std::numbers::pi * t);
  CHECK(kernel_transfer(parse_kernel("nearest"), t) == Approx(s));
  CHECK(kernel_transfer(parse_kernel("linear"), t) == Approx(s * s));
  CHECK(kernel_transfer(parse_kernel("bspline"), t) == Approx(s * s * s * s));
}

TEST_CASE("spatial weights", "[kernel]") {
  const KernelSpec cubic = parse_kernel("cubic"), b = parse_kernel("bspline"), kb = parse_kernel("kb6");
  CHECK(spatial_weight(cubic, 0.3) == 1.0);
  CHECK(spatial_weight(b, 0.5) == Approx(3.0));  // 3 / (2 + cos(pi))
  CHECK(spatial_weight(b, 0.0) == Approx(1.0));
  CHECK(spatial_weight(kb, 0.4) == Approx(1.0 / kernel_transfer(kb, 0.4)));
  CHECK(spatial_weight(parse_kernel("bspline+pre"), 0.25) ==
        Approx(3.0 / 2.0 / kernel_transfer(b, 0.25)));
  CHECK(same_spatial_weight(parse_kernel("nearest"), parse_kernel("cubic")));
  CHECK(same_spatial_weight(parse_kernel("kb6-pre"), parse_kernel("linear")));
  CHECK_FALSE(same_spatial_weight(parse_kernel("kb6"), parse_kernel("kb8")));
  CHECK_FALSE(same_spatial_weight(parse_kernel("kb6"), parse_kernel("es6")));
  CHECK_FALSE(same_spatial_weight(parse_kernel("cubic"), parse_kernel("cubic+pre")));
  CHECK_FALSE(same_spatial_weight(parse_kernel("bspline"), parse_kernel("cubic")));
  CHECK(same_spatial_weight(parse_kernel("es6"), parse_kernel("es6")));
}

TEST_CASE("tap polynomials reproduce the kernel", "[kernel]") {
  // Tolerance: float coefficients and Horner in float, 1e-6 relative to k(0);
  // the cubic pieces are exact up to that rounding, and KB (entire inside its
  // support) is fitted to < 1e-6 by degree W + 4. ES has a square-root cusp at
  // its support edge, of amplitude ~ its edge value e^-beta, where Chebyshev
  // converges only algebraically: measured 2.9e-5 (es4), 2.7e-6 (es5), i.e.
  // ~0.3 e^-beta; bound 0.5 e^-beta. That is far below the kernels' own
  // aliasing error (~1e-3 for es4), and degree W + 8 only halves it.
  for (const auto& k : all_kernels()) {
    INFO(kernel_name(k));
    const TapPolynomials p = make_tap_polynomials(k);
    const double k0 = kernel_value(k, 0.0);
    std::vector<float> w(k.width);
    double worst = 0, sum_dev = 0;
    // delta in (0, 1): at delta = 0 the last tap sits on the support edge
    // q = -W/2, where KB and ES jump to 0 and the polynomial holds the limit.
    for (int i = 0; i < 1000; ++i) {
      const double delta = (i + 0.5) / 1000.0;
      p.evaluate(static_cast<float>(delta), w.data());
      double s = 0;
      for (int j = 0; j < k.width; ++j) {
        const double exact = kernel_value(k, delta + 0.5 * k.width - 1 - j);
        worst = std::max(worst, std::abs(w[j] - exact) / k0);
        s += w[j];
      }
      sum_dev = std::max(sum_dev, std::abs(s - 1));
    }
    const double bound = k.type == KernelType::kExpSemicircle
                             ? std::max(1e-6, 0.5 * std::exp(-2.30 * k.width))
                             : 1e-6;
    CHECK(worst < bound);
    if (k.type != KernelType::kKaiserBessel && k.type != KernelType::kExpSemicircle)
      CHECK(sum_dev < 1e-6);  // partition of unity (B-spline too, as a convolution kernel)
  }
}
