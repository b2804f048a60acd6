// The voxelised head phantom rendered by FVR against its exact projections:
// the end-to-end accuracy of the engine under the geometry convention.
//
// Two references: project_phantom, the exact projection of the unsmoothed
// ellipsoids (what the paper compares with), and project_smoothed_phantom,
// the exact projection of the B-spline-smoothed field the voxels sample, which
// isolates the rendering error from the voxelisation.

#include <catch2/catch.hpp>

#include <cstdio>

#include "render/image_metrics.h"
#include "common/image_synthesis.h"
#include "server/phantom.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

using namespace fwvr;

namespace {

Image fvr(const Spectrum& sp, const ViewBasis& basis, int M, const std::string& kernel) {
  SliceRequest r{basis, M, 1.0, parse_kernel(kernel)};
  ImageSynthesiser synth(M);
  return synth.synthesise(extract_slice(sp, r, 2));
}

Spectrum build(const Volume& v, const std::string& kernel, double pad) {
  SpectrumOptions o;
  o.pad = pad;
  o.kernel = parse_kernel(kernel);
  o.threads = 2;
  return Spectrum::build(v, o);
}

}  // namespace

TEST_CASE("FVR of the 128^3 phantom against the analytic projection (cubic, 20 % padding)",
          "[slice][phantom]") {
  // Bounds are the measured NRMSE (range-normalised, render/image_metrics.h)
  // rounded up by ~25 %, for the paper's view (1, 0, 0) and an oblique one.
  // Measured: cubic 6.8 % / 6.9 % (exact / smoothed reference) at (1, 0, 0),
  // 4.6 % / 4.3 % oblique. The error is cubic's own, not the voxelisation's:
  // it is as large against the smoothed reference as against the exact one,
  // and kb6 on the same data reaches 0.6 % (next test). It is mostly dishing
  // (the head reaches t = x / P = 0.37 of the 160-voxel period at 20 %
  // padding, where Keys' khat has fallen) plus aliasing near the edges, the
  // artefacts of the paper's Figs. 3 and 4.
  // A kernel swap (linear at 20 %) must do measurably worse: the paper's
  // Fig. 3 ranking, checked so the bounds are not vacuous.
  const int N = 128;
  const auto ellipsoids = head_phantom();
  const Volume vol = voxelise_phantom(ellipsoids, {N, N, N});
  const Spectrum cubic = build(vol, "cubic", 0.2), linear = build(vol, "linear", 0.2);
  struct View {
    Vec3 d;
    double bound_exact, bound_smoothed;
  };
  for (const View& view : {View{{1, 0, 0}, 0.085, 0.085}, View{{1, 0.6, 0.35}, 0.058, 0.055}}) {
    const ViewBasis basis = make_view_basis(view.d);
    const Image exact = project_phantom(ellipsoids, vol.dims, basis, N, 1.0);
    const Image smooth = project_smoothed_phantom(ellipsoids, vol.dims, basis, N, 1.0);
    const Image c = fvr(cubic, basis, N, "cubic"), l = fvr(linear, basis, N, "linear");
    const double ce = nrmse(c, exact), cs = nrmse(c, smooth), le = nrmse(l, exact), ls = nrmse(l, smooth);
    std::printf("phantom 128^3 d=(%g,%g,%g): cubic NRMSE %.4f (exact) %.4f (smoothed); "
                "linear %.4f / %.4f\n", view.d.x, view.d.y, view.d.z, ce, cs, le, ls);
    INFO("direction " << view.d.x << "," << view.d.y << "," << view.d.z);
    CHECK(ce < view.bound_exact);
    CHECK(cs < view.bound_smoothed);
    CHECK(ls > 1.5 * cs);  // linear at 20 % is clearly worse (dishing, aliasing)
  }
}

TEST_CASE("FVR converges to the smoothed phantom's projection with padding and kernel width",
          "[slice][phantom]") {
  // At 100 % padding cubic's dishing and aliasing almost vanish (the paper's
  // Fig. 4: measured 5.7 % -> 1.1 %), and kb6 (premultiplied) at only 20 %
  // padding is better still (0.56 %): what remains is close to the data's
  // own sampling floor against the smoothed projection. The checks are the
  // orderings (measured margins 5x and 1.9x).
  const int N = 64;
  const auto ellipsoids = head_phantom();
  const Volume vol = voxelise_phantom(ellipsoids, {N, N, N});
  const ViewBasis basis = make_view_basis({1, 0.3, 0.2});
  const Image smooth = project_smoothed_phantom(ellipsoids, vol.dims, basis, N, 1.0);
  const double c02 = nrmse(fvr(build(vol, "cubic", 0.2), basis, N, "cubic"), smooth);
  const double c10 = nrmse(fvr(build(vol, "cubic", 1.0), basis, N, "cubic"), smooth);
  const double k02 = nrmse(fvr(build(vol, "kb6", 0.2), basis, N, "kb6"), smooth);
  std::printf("phantom 64^3 vs smoothed: cubic@0.2 %.4f cubic@1.0 %.4f kb6@0.2 %.4f\n", c02, c10, k02);
  CHECK(c10 < 0.5 * c02);
  CHECK(k02 < c10);  // kb6 at 20 % beats cubic at 100 % padding (which holds 4.1x the memory: 128^3 against 80^3)
}
