// The tolerance rule (server/method_choice.h): the 1-D error model against a
// brute-force 1-D interpolation, the rule's choices and refusals, and the
// end-to-end promise: on a band-limited volume the test makes itself (sum of
// anisotropic Gaussians on a non-cubic grid with anisotropic spacing, whose
// projections are exact, server/gaussian_volume.h), at random directions,
// the method chosen for eps renders with NRMSE <= eps.

#include <catch2/catch.hpp>

#include <cmath>
#include <complex>
#include <random>
#include <regex>

#include "common/image_synthesis.h"
#include "render/image_metrics.h"
#include "server/field_of_view.h"
#include "server/gaussian_volume.h"
#include "server/method_choice.h"
#include "server/phantom.h"
#include "server/slice_extractor.h"
#include "tests/support/test_support.h"

using namespace fwvr;
using Catch::Matchers::Contains;
using fwvr::testing::error_of;

namespace {

using cdouble = std::complex<double>;
constexpr double kPi = 3.14159265358979323846;

// 1-D brute force: a white signal of n samples filling its box, padded to p,
// weighted by the kernel's spatial weight, its DFT interpolated with the
// kernel at off-grid points, against the exact DTFT of the signal there.
// Returns sqrt(sum |interp - exact|^2 / sum |exact|^2) over the band.
double interpolation_error_1d(const KernelSpec& kernel, int n, int p, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0, 1);
  std::vector<double> f(n);
  for (double& x : f) x = g(rng);
  auto centred = [&](int i) { return i - n / 2; };
  std::vector<cdouble> F(p);
  for (int k = 0; k < p; ++k) {
    cdouble sum = 0;
    for (int i = 0; i < n; ++i) {
      const int c = centred(i);
      sum += f[i] * spatial_weight(kernel, double(c) / p) * std::polar(1.0, -2 * kPi * k * c / p);
    }
    F[k] = sum;
  }
  double err = 0, ref = 0;
  std::uniform_real_distribution<double> u(0, 1);
  for (int s = 0; s < 4 * p; ++s) {
    const double kappa = (u(rng) - 0.5) * p;
    cdouble exact = 0, interp = 0;
    for (int i = 0; i < n; ++i) exact += f[i] * std::polar(1.0, -2 * kPi * kappa * centred(i) / p);
    const int lo = static_cast<int>(std::floor(kappa - 0.5 * kernel.width)) + 1;
    for (int m = lo; m < lo + kernel.width; ++m)
      interp += kernel_value(kernel, kappa - m) * F[((m % p) + p) % p];
    err += std::norm(interp - exact);
    ref += std::norm(exact);
  }
  return std::sqrt(err / ref);
}

KernelSpec tuned(const char* name, double sigma) {
  KernelSpec k = parse_kernel(name);
  k.oversampling = sigma;
  return k;
}

// FVR image of one view on one thread.
Image render(const Spectrum& sp, const KernelSpec& k, const ViewBasis& b, int m, double s) {
  ImageSynthesiser synth(m);
  return synth.synthesise(extract_slice(sp, SliceRequest{b, m, s, k}, 2));
}

double reachable_in(const std::string& message) {
  std::smatch m;
  REQUIRE(std::regex_search(message, m, std::regex("best reachable ([0-9.e+-]+)")));
  return std::stod(m[1]);
}

}  // namespace

TEST_CASE("1-D model: brute-force interpolation error of a white signal stays below the rms model",
          "[method_choice]") {
  // For a white signal the error at kappa is sum_n f[n] eps(n, kappa), so its
  // relative rms is the rms over n of |eps| <= the rms of E (the model
  // without profile); E's max bounds it too. The lower bound (1/10 of the
  // model) keeps the model from being vacuous: measured ratios 0.27-0.55.
  const int n = 48, p = 60;  // sigma 1.25
  for (const char* name : {"linear", "cubic", "bspline", "kb4", "kb6", "es4", "es6", "es8"}) {
    const KernelSpec k = tuned(name, double(p) / n);
    const double measured = interpolation_error_1d(k, n, p, 5);
    const double model = axis_error_model(k, n, p);
    INFO(name << ": measured " << measured << ", model " << model << ", bound " << axis_error_bound(k, double(p) / n));
    CHECK(measured <= model);
    CHECK(measured <= axis_error_bound(k, double(p) / n));
    CHECK(measured >= model / 10);
  }
}

TEST_CASE("1-D model: error falls with width and padding, ES near FINUFFT's exp(-pi W sqrt(1 - 1/sigma))",
          "[method_choice]") {
  for (double sigma : {1.25, 1.5, 2.0}) {
    double last = 1e300;
    for (int w = 4; w <= 8; ++w) {
      const double e = axis_error_bound(tuned(("es" + std::to_string(w)).c_str(), sigma), sigma);
      CHECK(e < last);
      last = e;
      // Same decay to within a factor 30 either way (the bound is exact
      // for our kernel; FINUFFT's is its asymptotic rate).
      const double finufft = std::exp(-kPi * w * std::sqrt(1 - 1 / sigma));
      CHECK(e / finufft < 30);
      CHECK(e / finufft > 1.0 / 30);
    }
  }
  CHECK(axis_error_bound(tuned("kb6", 2.0), 2.0) < axis_error_bound(tuned("kb6", 1.25), 1.25));
  CHECK(axis_error_bound(tuned("cubic", 2.0), 2.0) < axis_error_bound(tuned("cubic", 1.25), 1.25));
  // A profile concentrated at the centre weighs the box edge's error out.
  std::vector<double> centre(64, 0.0);
  centre[32] = 1;
  CHECK(axis_error_model(tuned("es6", 1.25), 64, 80, &centre) < axis_error_model(tuned("es6", 1.25), 64, 80));
}

TEST_CASE("rule: the default tolerance on the phantom picks the clean default method", "[method_choice]") {
  const Volume v = voxelise_phantom({128, 128, 128});
  MethodRequest r;
  r.profile = volume_profile(v);
  const MethodChoice c = choose_method(v.dims, r);
  INFO(describe(c));
  CHECK(kernel_name(c.kernel) == kDefaultKernelName);
  CHECK(c.pad == Approx(0.2));
  CHECK(c.storage == SpectrumStorage::kFloat32);
  CHECK(c.predicted_error <= kDefaultTolerance);
  CHECK(suppresses_replicas(c.kernel, c.kernel.oversampling));  // peak ghost < 1e-3 (issue #10)
}

TEST_CASE("rule: tighter tolerances cost more, every choice meets its tolerance", "[method_choice]") {
  const std::array<int, 3> dims{96, 80, 64};
  MethodRequest r;
  r.memory_limit = spectrum_stored_bytes(padded_dims_for(dims, 1.0), SpectrumStorage::kFloat32);
  double last_cost = 0;
  for (double eps : {1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6}) {
    r.tolerance = eps;
    const MethodChoice c = choose_method(dims, r);
    INFO(eps << ": " << describe(c));
    CHECK(c.meets);
    CHECK(c.predicted_error <= eps);
    CHECK(c.bytes <= r.memory_limit);
    CHECK(c.cost >= last_cost);
    last_cost = c.cost;
    // Nothing cheaper meets eps.
    for (const MethodChoice& o : method_candidates(dims, r))
      if (o.meets) CHECK(o.cost >= c.cost);
    // Two-byte storage only where its error is below eps / 3.
    if (c.storage != SpectrumStorage::kFloat32) CHECK(c.storage_error <= eps / 3);
  }
}

TEST_CASE("rule: half storage follows the tolerance", "[method_choice]") {
  const std::array<int, 3> dims{96, 80, 64};
  MethodRequest r;
  r.tolerance = 1e-2;  // half's 2e-4 is far below eps / 3: chosen, it halves the memory
  CHECK(choose_method(dims, r).storage == SpectrumStorage::kHalf);
  r.tolerance = 5e-4;  // above eps / 3: float only
  CHECK(choose_method(dims, r).storage == SpectrumStorage::kFloat32);
  for (const MethodChoice& c : method_candidates(dims, r))
    if (c.storage == SpectrumStorage::kHalf) CHECK_FALSE(c.meets);
  // After the build: the measured error replaces the prediction, and is checked.
  MethodChoice half = evaluate_method(dims, parse_kernel("es6"), 0.2, SpectrumStorage::kHalf);
  check_measured_storage(half, 2e-4, 1e-3);
  CHECK(half.storage_error == 2e-4);
  CHECK(half.predicted_error == Approx(half.interpolation_error + 2e-4));
  CHECK_THAT(error_of([&] { check_measured_storage(half, 4e-4, 1e-3); }), Contains("storage measured"));
}

TEST_CASE("rule: a tolerance the memory limit cannot meet is refused with the best reachable eps",
          "[method_choice]") {
  const std::array<int, 3> dims{96, 80, 64};
  MethodRequest r;
  r.tolerance = 1e-7;  // default memory limit: float at pad 0.2
  const std::string msg = error_of([&] { choose_method(dims, r); });
  INFO(msg);
  CHECK_THAT(msg, Contains("cannot be met within the memory limit"));
  const double best = reachable_in(msg);
  CHECK(best > 1e-7);
  // It is the best within the limit: the lowest prediction of any candidate that fits.
  const size_t limit = spectrum_stored_bytes(padded_dims_for(dims, 0.2), SpectrumStorage::kFloat32);
  double lowest = 1e300;
  for (const MethodChoice& c : method_candidates(dims, r))
    if (c.bytes <= limit) lowest = std::min(lowest, c.predicted_error);
  CHECK(best == Approx(lowest).epsilon(0.01));
  CHECK(best >= lowest);  // rounded up: that eps is then granted
  r.tolerance = best;
  CHECK(choose_method(dims, r).predicted_error <= r.tolerance);
  // More memory reaches further.
  r.tolerance = 1e-6;
  CHECK_THAT(error_of([&] { choose_method(dims, r); }), Contains("best reachable"));
  r.memory_limit = spectrum_stored_bytes(padded_dims_for(dims, 1.0), SpectrumStorage::kFloat32);
  CHECK(choose_method(dims, r).predicted_error <= 1e-6);
  // A fixed kernel narrows the rule and is named.
  r.kernel = parse_kernel("cubic");
  CHECK_THAT(error_of([&] { choose_method(dims, r); }), Contains("kernel cubic"));
  // No memory at all.
  r = MethodRequest{};
  r.memory_limit = 1024;
  CHECK_THAT(error_of([&] { choose_method(dims, r); }), Contains("no method fits"));
}

TEST_CASE("build: the storage error is measured (0 for float, fp16's rounding for half)", "[method_choice]") {
  const Volume v = voxelise_phantom({32, 32, 32});
  const auto build = [&](SpectrumStorage st) {
    SpectrumOptions o;
    o.storage = st;
    o.kernel = parse_kernel("es6");
    o.threads = 2;
    return Spectrum::build(v, o).storage_error();
  };
  CHECK(build(SpectrumStorage::kFloat32) == 0);
  const double half = build(SpectrumStorage::kHalf);
  // The prediction is fp16's rms rounding for values spread evenly in log.
  CHECK(half == Approx(predicted_storage_error(SpectrumStorage::kHalf, {40, 40, 40})).epsilon(0.25));
  CHECK(build(SpectrumStorage::kInt16) > half);  // one step over the whole range
}

TEST_CASE("rule: invalid tolerances and pads are refused", "[method_choice]") {
  const std::array<int, 3> dims{32, 32, 32};
  for (double eps : {0.0, -1e-3, 1.0, 2.0, std::nan(""), HUGE_VAL}) {
    MethodRequest r;
    r.tolerance = eps;
    CHECK_THAT(error_of([&] { choose_method(dims, r); }), Contains("tolerance must be"));
  }
  MethodRequest r;
  r.max_pad = 0.1;
  CHECK_THAT(error_of([&] { choose_method(dims, r); }), Contains("largest padding"));
  r = MethodRequest{};
  r.pad = 9;
  CHECK_THAT(error_of([&] { choose_method(dims, r); }), Contains("pad must be"));
}

TEST_CASE("tolerance end to end: NRMSE <= eps on a Gaussian volume at random directions", "[method_choice]") {
  const std::array<int, 3> dims{64, 56, 48};
  const std::array<double, 3> spacing{1.0, 1.2, 1.4};
  const auto blobs = random_gaussian_blobs(dims, spacing, 6, 2026);
  const Volume v = voxelise_gaussians(blobs, dims, spacing);
  const int m = 64;
  const double s = fit_pixel(dims, spacing, m);
  std::mt19937 rng(14);
  std::normal_distribution<double> n01(0, 1);
  std::vector<ViewBasis> views;
  for (int i = 0; i < 4; ++i) views.push_back(make_view_basis({n01(rng), n01(rng), n01(rng)}));

  MethodRequest r;
  r.profile = volume_profile(v);
  r.memory_limit = spectrum_stored_bytes(padded_dims_for(dims, 1.0), SpectrumStorage::kFloat32);
  for (double eps : {1e-2, 1e-4, 1e-6}) {
    r.tolerance = eps;
    MethodChoice c = choose_method(dims, r);
    SpectrumOptions o;
    o.pad = c.pad;
    o.kernel = c.kernel;
    o.storage = c.storage;
    o.threads = 2;
    const Spectrum sp = Spectrum::build(v, o);
    check_measured_storage(c, sp.storage_error(), eps);
    for (const ViewBasis& b : views) {
      const Image ref = project_gaussians(blobs, b, m, s);
      const double achieved = nrmse(render(sp, c.kernel, b, m, s), ref, object_mask(ref));
      INFO("eps " << eps << ": " << describe(c) << ", achieved " << achieved);
      CHECK(achieved <= eps);
    }
  }
}
