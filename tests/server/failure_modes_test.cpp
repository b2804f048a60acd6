// Where Fourier volume rendering fails, one test per failure mode found by
// bench/stability_bench.cpp (docs/results.md, section "Where the method
// fails"). Each test states the failure as a measured property, so it fails
// when the behaviour changes: a kernel that stops dishing, a refusal that
// disappears, a storage format that gets worse. Volumes are small (60^3 -
// 64^3) so the file runs in seconds; the bench measures the same effects at
// 128^3 - 256^3.

#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "client/progressive_image.h"
#include "common/error.h"
#include "render/image_metrics.h"
#include "common/image_synthesis.h"
#include "server/phantom.h"
#include "server/volume_io.h"
#include "common/wavelet_filters.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/interpolation_kernel.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

using namespace fwvr;
using fwvr::testing::build_spectrum;

namespace {

Image render(const Spectrum& sp, Vec3 d, int m, double s, const std::string& kernel) {
  SliceRequest r;
  r.basis = make_view_basis(d);
  r.size = m;
  r.pixel = s;
  r.kernel = parse_kernel(kernel);
  ImageSynthesiser synth(m);
  return synth.synthesise(extract_slice(sp, r, 2));
}

// Hard-edged uniform cube of density 1, side 0.8 N, centred.
Volume uniform_cube(int n) {
  Volume v;
  v.dims = {n, n, n};
  v.name = "cube";
  v.data.assign(v.voxel_count(), 0.f);
  const int side = n * 4 / 5, lo = n / 2 - side / 2;
  for (int k = lo; k < lo + side; ++k)
    for (int j = lo; j < lo + side; ++j)
      for (int i = lo; i < lo + side; ++i) v.at(i, j, k) = 1.f;
  return v;
}

// Ratio FVR / voxel sum on the central row of the cube seen along +x,
// averaged over the columns whose |t| = |y| / P lies in [t_lo, t_hi].
double cube_ratio(const Image& img, int n, int m, int P, double t_lo, double t_hi) {
  const int side = n * 4 / 5, lo = n / 2 - side / 2;
  double sum = 0;
  int count = 0;
  for (int c = 0; c < m; ++c) {
    const int j = n / 2 - (c - m / 2);  // u = -y for this view
    const double t = std::abs(double(c - m / 2)) / P;
    if (j < lo || j >= lo + side || t < t_lo || t > t_hi) continue;
    sum += img.at(c, m / 2) / side;
    ++count;
  }
  REQUIRE(count > 0);
  return sum / count;
}

double ghost_fraction(const Image& img, const Image& support) {
  double out = 0, all = 0;
  for (size_t i = 0; i < img.pixels.size(); ++i) {
    const double v = img.pixels[i];
    all += v * v;
    if (support.pixels[i] == 0.f) out += v * v;
  }
  return out / all;
}

}  // namespace

TEST_CASE("dishing: linear interpolation at 20 % padding darkens the edges as khat predicts", "[failure][dishing]") {
  // Uniform cube N = 64 (side 51) seen along +x into M = 128, s = 1 (the
  // paper's geometry, field of view 2N). The image is the volume weighted by
  // khat(y / P) w(y / P) (docs/method.md), plus the replicas that fold into the
  // field: linear at pad 0.2 (P = 80) gives sinc^2(0.3) ~ 0.74 at the cube's
  // edge columns |t| in [0.27, 0.31]. Bounds: the ratio within 0.08 of the
  // model (aliasing adds a few %; values printed), and below 0.85 (the
  // failure); cubic at the same pad above 0.85 (the paper: "almost
  // negligible"), and linear at pad 1.0 (P = 128 = M: the slice is on the
  // grid, exact) within 1e-3 of 1.
  const int n = 64, m = 128;
  const Volume cube = uniform_cube(n);
  auto edge = [&](const std::string& kernel, double pad, double* model) {
    const Spectrum sp = build_spectrum(cube, kernel, pad);
    const int P = sp.padded_dims()[1];
    const double t_hi = (n * 2 / 5 - 0.5) / P, t_lo = t_hi - 3.0 / P;
    const KernelSpec k = parse_kernel(kernel);
    *model = 0.5 * (kernel_transfer(k, t_lo) * spatial_weight(k, t_lo) +
                    kernel_transfer(k, t_hi) * spatial_weight(k, t_hi));
    return cube_ratio(render(sp, {1, 0, 0}, m, 1.0, kernel), n, m, P, t_lo, t_hi);
  };
  double model_lin = 0, model_cub = 0, model_lin1 = 0;
  const double lin = edge("linear", 0.2, &model_lin), cub = edge("cubic", 0.2, &model_cub);
  const double lin1 = edge("linear", 1.0, &model_lin1);
  std::printf("dishing at the cube edge: linear@0.2 %.3f (model %.3f), cubic@0.2 %.3f (model %.3f), "
              "linear@1.0 %.3f (model %.3f)\n",
              lin, model_lin, cub, model_cub, lin1, model_lin1);
  CHECK(std::abs(lin - model_lin) < 0.08);
  CHECK(lin < 0.85);
  CHECK(cub > 0.85);
  CHECK(std::abs(lin1 - 1) < 1e-3);
}

TEST_CASE("aliasing: replicas outside the object shrink with padding and kernel quality", "[failure][aliasing]") {
  // Head phantom 64^3, oblique view (off the grid at every pad). Ghost energy
  // = fraction of image energy where the smoothed phantom's exact projection
  // is zero. The ordering is the paper's (Fig. 3): linear at 20 % shows
  // replicas, cubic far fewer, 100 % padding none; the gridding kernels at
  // 100 % leave a residue set by the voxelisation. Bounds (values printed;
  // the bench measures the same at 128^3): linear@0 above 1 % (the failure
  // exists), linear@0.2 at least 2x cubic@0.2 and 2x linear@1.0, kb6@1.0
  // below a tenth of linear@0.
  const int n = 64;
  const Volume vol = voxelise_phantom({n, n, n});
  const auto head = head_phantom();
  const Vec3 d{1, 0.7, 0.4};
  const Image support = project_smoothed_phantom(head, vol.dims, make_view_basis(d), n, 1.0);
  auto ghosts = [&](const std::string& kernel, double pad) {
    return ghost_fraction(render(build_spectrum(vol, kernel, pad), d, n, 1.0, kernel), support);
  };
  const double lin0 = ghosts("linear", 0.0), lin02 = ghosts("linear", 0.2), cub02 = ghosts("cubic", 0.2);
  const double lin1 = ghosts("linear", 1.0), kb6_1 = ghosts("kb6", 1.0);
  std::printf("ghost energy: linear@0 %.3e linear@0.2 %.3e cubic@0.2 %.3e linear@1 %.3e kb6@1 %.3e\n", lin0,
              lin02, cub02, lin1, kb6_1);
  CHECK(lin0 > 1e-2);
  CHECK(lin02 > 2 * cub02);
  CHECK(lin02 > 2 * lin1);
  CHECK(kb6_1 < 0.1 * lin0);
}

TEST_CASE("premultiplying a short kernel amplifies the error instead of removing it", "[failure][premultiply]") {
  // The paper does not premultiply: for linear interpolation 1 / sinc^2
  // boosts the aliased replicas along with the object. NRMSE over the
  // object against the smoothed phantom's exact projection, 64^3 head,
  // oblique view, pad 0.2. Measured at 128^3: linear 0.10, linear+pre 0.21
  // (bench/accuracy_bench, render section). Bound: +pre at least 1.3 x worse
  // for linear; for the wide KB kernel premultiplication is what makes it
  // good (kb6 with it below kb6-pre).
  const int n = 64;
  const Volume vol = voxelise_phantom({n, n, n});
  const auto head = head_phantom();
  const Vec3 d{1, 0.7, 0.4};
  const ViewBasis b = make_view_basis(d);
  const Image ref = project_smoothed_phantom(head, vol.dims, b, n, 1.0);
  std::vector<std::uint8_t> mask(ref.pixels.size());
  const float mx = *std::max_element(ref.pixels.begin(), ref.pixels.end());
  for (size_t i = 0; i < mask.size(); ++i) mask[i] = ref.pixels[i] > 0.01f * mx;
  auto err = [&](const std::string& kernel) { return nrmse(render(build_spectrum(vol, kernel, 0.2), d, n, 1.0, kernel), ref, mask); };
  const double lin = err("linear"), lin_pre = err("linear+pre"), kb = err("kb6"), kb_plain = err("kb6-pre");
  std::printf("premultiplication: linear %.3e linear+pre %.3e kb6 %.3e kb6-pre %.3e\n", lin, lin_pre, kb, kb_plain);
  CHECK(lin_pre > 1.3 * lin);
  CHECK(kb < kb_plain);
}

TEST_CASE("too many wavelet levels for the filter length are refused everywhere", "[failure][levels]") {
  // bench/stability_bench (stability_levels.csv) measures the level-J
  // approximation of a 256^2 head slice against the same transform of the
  // slice zero-padded to 8M: the circular wrap of the filters costs 1.4e-3
  // at J = 3 and jumps to 1.1e-2 at J = 4, for spline2 and cdf97 alike
  // (their reaches differ by only 1.3x). The rule of
  // common/wavelet_filters.h (4 R_J <= M) allows J <= 3 for both at
  // M = 256, as the paper says for spline2, and J <= 7 for Haar. Refused
  // depths must be refused by every entry point, before anything is
  // computed.
  CHECK(max_levels(Wavelet::kSpline2, 256) == 3);
  CHECK(max_levels(Wavelet::kCdf97, 256) == 3);
  CHECK(max_levels(Wavelet::kHaar, 256) == 7);
  CHECK(max_levels(Wavelet::kSpline2, 128) == 2);
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const int M = 256, J = max_levels(w, M) + 1;
    INFO(wavelet_name(w) << " J = " << J);
    CHECK_THROWS_AS(check_levels(w, M, J), Error);
    const FilterBank bank = make_filter_bank(w, M);
    const HalfSpectrum a0(M);
    CHECK_THROWS_AS(fourier_wavelet_decompose(a0, bank, J), Error);
    CHECK_THROWS_AS(NonpyramidalReconstructor(bank, J), Error);
    CHECK_THROWS_AS(ProgressiveImage(bank, J), Error);
    CHECK_NOTHROW(fourier_wavelet_decompose(a0, bank, J - 1));
  }
}

TEST_CASE("int16 spectrum storage costs several times the error of half", "[failure][storage]") {
  // The paper's int16 format maps every component linearly to the full range
  // of short with ONE scale for the whole spectrum; its step is
  // max|F| / 32767, large against the high frequencies (the spectrum's
  // dynamic range |F(0)| / rms|F| is ~1e3 for the phantom, ~3e3 for the CT
  // head). fp16 keeps 11 bits relative to every value. Measured (printed):
  // 64^3 int16 1.3e-4, half 4.7e-5 (2.9x); the bench at 128^3 / the CT head:
  // int16 3e-4 / 3-5e-4, half 4-6e-5 (5-8x; the gap grows with N, as the
  // dynamic range does). Bounds: int16 within 2e-3 NRMSE of the float
  // image and at least 2x the half error; half within 3e-4.
  const int n = 64;
  const Volume vol = voxelise_phantom({n, n, n});
  const Vec3 d{1, 0.7, 0.4};
  const Image ref = render(build_spectrum(vol, "cubic", 0.2), d, n, 1.0, "cubic");
  const double e16 = nrmse(render(build_spectrum(vol, "cubic", 0.2, SpectrumStorage::kInt16), d, n, 1.0, "cubic"), ref);
  const double eh = nrmse(render(build_spectrum(vol, "cubic", 0.2, SpectrumStorage::kHalf), d, n, 1.0, "cubic"), ref);
  std::printf("storage vs float: int16 %.3e half %.3e\n", e16, eh);
  CHECK(e16 < 2e-3);
  CHECK(eh < 3e-4);
  CHECK(e16 > 2 * eh);
}

#if FWVR_HAVE_DATA
TEST_CASE("int16 storage of the CT head: error bound", "[failure][storage][data][slow]") {
  // The real CT head (256 x 256 x 113, spacing 1 x 1 x 2 mm, CT numbers up to
  // ~3000): the volume of high dynamic range the paper's int16 claim is
  // tested on. Measured by the bench: int16 NRMSE 2.7e-4 (axis) / 4.7e-4
  // (oblique) of the float image, half 6e-5. Bound: int16 below 1.5e-3.
  const Volume vol = read_volume(std::string(FWVR_DATA_DIR) + "/cthead_stanford/CThead.nhdr");
  const Vec3 d{1, 0.7, 0.4};
  const Image ref = render(build_spectrum(vol, "cubic", 0.2), d, 256, 1.0, "cubic");
  const double e16 = nrmse(render(build_spectrum(vol, "cubic", 0.2, SpectrumStorage::kInt16), d, 256, 1.0, "cubic"), ref);
  std::printf("CT head int16 vs float: %.3e\n", e16);
  CHECK(e16 < 1.5e-3);
}
#endif

TEST_CASE("anisotropic spacing: pixels finer than the coarse axis must not alias into stripes", "[failure][anisotropic]") {
  // Found by the stability bench on the engine before commit 0538c22 ("band-
  // limit slices to the spectrum's fundamental cell"), which fixed it; kept
  // as its regression test. A 64 x 64 x 32 head with spacing (1, 1, 2), seen along +x with
  // the default pixel s = min spacing = 1: the slice reaches w_z = 0.5 / mm,
  // twice the volume's Nyquist along z (0.25 / mm), where the periodic
  // spectrum repeats; without band-limiting the image showed the z sampling
  // as a comb (every other row dark). NRMSE against the analytic projection
  // (the same world object: the 64^3 grid's mapping): 0.52 along +x before
  // the fix, 0.087 after, against 0.078 for the isotropic 64^3 volume.
  // Bound: below 0.15 (about twice the isotropic error, far below the comb).
  const auto head = head_phantom();
  Volume vol = voxelise_phantom(head, {64, 64, 32});
  vol.spacing = {1, 1, 2};
  const Vec3 d{1, 0, 0};
  const Image img = render(build_spectrum(vol, "cubic", 0.2), d, 64, 1.0, "cubic");
  const Image ref = project_phantom(head, {64, 64, 64}, make_view_basis(d), 64, 1.0);
  const double e = nrmse(img, ref);
  std::printf("anisotropic (1,1,2) along +x: NRMSE %.3e\n", e);
  CHECK(e < 0.15);
}
