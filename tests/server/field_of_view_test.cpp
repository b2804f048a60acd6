// The default field of view (fit) and the replica rule of
// server/field_of_view.h: a field of view wider than the period is refused
// for a kernel that lets copies through, and clean for one that does not.
//
// Geometry: the head phantom 48^3 at pad 0.2 (P = 60 per axis: the first copy
// starts 36 voxels off centre); M = 96 at s = 1 is twice the volume, so the
// picture reaches 48 voxels off centre along the screen axes. Ghost peak =
// max |img - ref| / max ref where the smoothed phantom projects to zero, ref
// = kb8 @ pad 1.0 (the interpolation-free stand-in of docs/results.md).
// Measured here (front / oblique): cubic 0.073 / 0.107 (the copies the rule
// refuses), es5 9.5e-4 / 7.7e-4 (refused: W = 5 is 1.1e-3 at 128^3), es6
// 2.3e-4 / 1.9e-4 and kb6 1.2e-4 / 1.1e-4, below the 1e-3 of "invisible",
// the bound.

#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <algorithm>
#include <cmath>

#include "common/image_synthesis.h"
#include "server/phantom.h"
#include "server/field_of_view.h"
#include "server/slice_extractor.h"

using namespace fwvr;
using Catch::Matchers::Contains;
using fwvr::testing::build_spectrum;
using fwvr::testing::error_of;

namespace {

Image render(const Spectrum& sp, const ViewBasis& b, int m, double s, const std::string& kernel) {
  SliceRequest rq{b, m, s, parse_kernel(kernel)};
  ImageSynthesiser synth(m);
  return synth.synthesise(extract_slice(sp, rq, 2));
}

double ghost_peak(const Image& img, const Image& ref, const Image& smoothed) {
  double peak = 0, mx = 0;
  for (size_t i = 0; i < img.pixels.size(); ++i) {
    mx = std::max(mx, double(ref.pixels[i]));
    if (smoothed.pixels[i] == 0.f) peak = std::max(peak, std::abs(double(img.pixels[i]) - ref.pixels[i]));
  }
  return peak / mx;
}

}  // namespace

TEST_CASE("fit: the largest extent fills the image", "[field_of_view]") {
  CHECK(fit_pixel({256, 256, 113}, {1, 1, 2}, 256) == Approx(1.0));
  CHECK(fit_pixel({512, 512, 100}, {0.5, 0.5, 3.0}, 512) == Approx(300.0 / 512));
  CHECK(fit_pixel({64, 64, 64}, {1, 1, 1}, 128) == Approx(0.5));
}

TEST_CASE("only wide premultiplied gridding kernels at >= 20 % padding pass copies", "[field_of_view]") {
  CHECK(suppresses_replicas(parse_kernel("es6"), 1.2));
  CHECK(suppresses_replicas(parse_kernel("kb8"), 2.0));
  CHECK_FALSE(suppresses_replicas(parse_kernel("es5"), 1.2));
  CHECK_FALSE(suppresses_replicas(parse_kernel("kb6-pre"), 1.2));
  CHECK_FALSE(suppresses_replicas(parse_kernel("es6"), 1.1));
  CHECK_FALSE(suppresses_replicas(parse_kernel("cubic"), 2.0));
  CHECK_FALSE(suppresses_replicas(parse_kernel("bspline"), 2.0));
}

TEST_CASE("a field of view wider than the period is refused or clean, never ghosted", "[field_of_view]") {
  const int n = 48, m = 2 * n;
  const Volume vol = voxelise_phantom({n, n, n});
  const auto head = head_phantom();
  const Spectrum ref_sp = build_spectrum(vol, "kb8", 1.0);
  for (const Vec3 d : {Vec3{0, 1, 0}, Vec3{1, 0.7, 0.4}}) {
    const ViewBasis b = make_view_basis(d);
    const Image ref = render(ref_sp, b, m, 1.0, "kb8");
    const Image smoothed = project_smoothed_phantom(head, vol.dims, b, m, 1.0);
    for (const char* k : {"cubic", "bspline", "kb4", "es5", "es6", "kb6"}) {
      INFO("kernel " << k << ", direction " << d.x << "," << d.y << "," << d.z);
      const Spectrum sp = build_spectrum(vol, k, 0.2);
      REQUIRE(sp.padded_dims()[0] == 60);
      const KernelSpec spec = sp.resolve(parse_kernel(k));
      // The fit is always accepted.
      CHECK(error_of([&] { check_field_of_view(sp, spec, b, n, fit_pixel(vol.dims, vol.spacing, n)); }).empty());
      const std::string refusal = error_of([&] { check_field_of_view(sp, spec, b, m, 1.0); });
      const double peak = ghost_peak(render(sp, b, m, 1.0, k), ref, smoothed);
      INFO("ghost peak " << peak << ", refusal \"" << refusal << "\"");
      if (refusal.empty()) {
        CHECK(peak < 1e-3);
      } else {
        CHECK_THAT(refusal, Contains("--pad"));
        CHECK_THAT(refusal, Contains("--fit"));
      }
      // The rule is not vacuous: what it refuses is ghosted.
      if (std::string(k) == "cubic") CHECK(peak > 1e-2);
    }
  }
}
