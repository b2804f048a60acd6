// fwvr-stability-bench: where the method fails, one CSV per study (never run
// by ctest). Files written into --out-dir (default "."):
//
//   stability_aliasing.csv  ghost energy against kernel and padding: head
//     phantom 128^3 -> 256 x 256, s = 1 (the paper's geometry: a field of
//     view of 2N, so the first replica of the padded volume, at distance P,
//     lands inside the picture near its edge and the second, at 2P, folds
//     back between the centre and the first); ghost_fraction = sum of img^2 where the analytic
//     projection is zero / sum of img^2 over the image; ghost_peak = max |img|
//     there / max img. "Zero" is taken from the smoothed phantom's exact
//     projection (project_smoothed_phantom == 0), which is zero only 1.5
//     voxels beyond the ellipsoids' support: the voxeliser's own spread is not
//     counted as a ghost. NB: along +x at pad 1.0 the slice lands on the
//     spectrum grid (P = M), so every interpolating kernel is exact there;
//     the oblique view is off the grid at every pad.
//   default_method.csv      peak ghost and per-view cost per kernel at the
//     default padding (see default_method_study).
//   stability_dishing.csv   intensity fall-off: a hard-edged uniform cube of
//     density 1, side 0.8 N, N = 128, viewed along +x with M = 2N = 256,
//     s = 1 (the paper's geometry: off the spectrum grid except at pad 1.0,
//     where P = M and the slice is exact; replicas of the padded volume
//     fold into the field as in Fig. 3, so the curve holds dishing and
//     aliasing together); ratio = FVR /
//     voxel sum along x on the central row, against t = (c - M/2) / P (the
//     position in units of the padded length, where khat(t) acts) and the
//     model khat(t) w(t) (kernel_transfer times spatial_weight: 1 for the
//     premultiplied kernels, the prefilter for the B-spline).
//   stability_levels.csv    too many levels: FWD / FWR written out in this
//     file with the formulas of docs/method.md section 2 on full complex arrays
//     in double, so depths the engine refuses can be measured. Per wavelet
//     and J = 1 .. log2(M) - 1:
//       wrap_nrmse   level-J approximation image of the M x M slice (periodic,
//                    the engine's transform) against the approximation of the
//                    same image zero-padded to 8M (offset 2M, a multiple of
//                    2^J), cropped: what the circular wrap of the filters
//                    costs; the reference itself wraps once the image
//                    smeared by the reach, M + 2 R_J, exceeds 8M
//                    (ref_wraps = 1; never for J <= 7);
//       reach        R_J of approximation_reach (0 for Haar), the quantity
//                    the engine's rule 4 R_J <= M tests;
//       approx_nrmse level-J approximation image against the full image;
//       final_nrmse  reconstruction from all bands against the slice's image
//                    (perfect reconstruction), and final_q_nrmse with every
//                    band quantised to int16 (the streamed path);
//       engine_diff  max |A_J(here) - A_J(engine)| / max |A_J| where the
//                    engine accepts J (-1 where it refuses); refused = 1
//                    above max_levels(). "spline2_41" uses the paper's
//                    41-tap truncated duals (filter_taps) instead of the
//                    exact ones, which breaks perfect reconstruction.
//   stability_quant_bands.csv  per-band int16 error of the J = 3 bands of the
//     phantom slice: rms and max of (dequantised - band) relative to the
//     band's rms and max.
//   stability_storage.csv   float / int16 / half spectrum storage on the
//     phantom and on the CT head (--data-dir, cthead_stanford/CThead.nhdr):
//     NRMSE of the image against the float image (whole image and object,
//     mask float image > 1 % of its max), and the spectrum's dynamic range
//     |F(0)| / rms |F| (rms over 20000 random indices).
//   stability_placement.csv  off-centre, box-filling, small, non-cubic and
//     anisotropic volumes, directions on, near and off the axes: NRMSE over
//     the object against the analytic projection of the unsmoothed
//     ellipsoids and, where the voxeliser's smoothing is isotropic in world
//     units, of the smoothed field; ghost fraction; sum rule error
//     |pixel sum s^2 - voxel sum voxel volume| / voxel sum voxel volume.
// Usage: fwvr-stability-bench [--out-dir DIR] [--quick] [--data-dir DIR]

#include <algorithm>
#include <chrono>
#include <cmath>
#include <complex>
#include <cstdio>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "bench/csv.h"
#include "client/dequantiser.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "render/image_metrics.h"
#include "common/image_synthesis.h"
#include "common/parallel.h"
#include "server/phantom.h"
#include "server/volume_io.h"
#include "common/wavelet_filters.h"
#include "common/timing.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/interpolation_kernel.h"
#include "render/offline_render.h"
#include "server/quantiser.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

namespace fwvr {
namespace {

using cdouble = std::complex<double>;

using Csv = CsvFile;

Spectrum build(const Volume& vol, const std::string& kernel, double pad,
               SpectrumStorage storage = SpectrumStorage::kFloat32) {
  SpectrumOptions o;
  o.pad = pad;
  o.kernel = parse_kernel(kernel);
  o.storage = storage;
  return Spectrum::build(vol, o);
}

Image render(const Spectrum& sp, const ViewBasis& basis, int m, double pixel, const std::string& kernel) {
  SliceRequest rq;
  rq.basis = basis;
  rq.size = m;
  rq.pixel = pixel;
  rq.kernel = parse_kernel(kernel);
  ImageSynthesiser synth(m);
  return synth.synthesise(extract_slice(sp, rq));
}

std::vector<std::uint8_t> mask_above(const Image& ref, double fraction) {
  float mx = 0;
  for (float v : ref.pixels) mx = std::max(mx, v);
  std::vector<std::uint8_t> mask(ref.pixels.size());
  for (size_t i = 0; i < mask.size(); ++i) mask[i] = ref.pixels[i] > fraction * mx;
  return mask;
}

// Fraction of the image energy where the analytic projection is zero, and
// the largest |value| there relative to the image maximum.
std::pair<double, double> ghosts(const Image& img, const Image& analytic) {
  double outside = 0, total = 0, peak = 0, mx = 0;
  for (size_t i = 0; i < img.pixels.size(); ++i) {
    const double v = img.pixels[i];
    total += v * v;
    mx = std::max(mx, std::abs(v));
    if (analytic.pixels[i] == 0.f) {
      outside += v * v;
      peak = std::max(peak, std::abs(v));
    }
  }
  return {total > 0 ? outside / total : 0, mx > 0 ? peak / mx : 0};
}

const std::vector<double> kPadsFull = {0.0, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0};
const std::vector<double> kPadsQuick = {0.0, 0.2, 1.0};

// ---------------------------------------------------------------- aliasing
void aliasing_study(const std::string& dir, bool quick) {
  Csv csv(dir + "/stability_aliasing.csv", "N,direction,kernel,pad,P,ghost_fraction,ghost_peak,nrmse_obj");
  // ghost region: where even the smoothed phantom projects to zero.
  const int n = 128, m = 2 * n;
  const Volume vol = voxelise_phantom({n, n, n});
  const auto head = head_phantom();
  const std::vector<std::string> kernels = {"nearest", "linear",  "cubic",      "bspline", "kb4",
                                            "kb6",     "es6",     "linear+pre", "cubic+pre", "kb6-pre"};
  struct Dir {
    const char* name;
    Vec3 d;
  };
  for (const Dir& dr : {Dir{"axis", {1, 0, 0}}, Dir{"oblique", {1, 0.7, 0.4}}}) {
    const ViewBasis b = make_view_basis(dr.d);
    const Image analytic = project_phantom(head, vol.dims, b, m, 1.0);
    const Image smoothed = project_smoothed_phantom(head, vol.dims, b, m, 1.0);
    const auto mask = mask_above(analytic, 0.01);
    for (double pad : quick ? kPadsQuick : kPadsFull)
      for (const std::string& k : kernels) {
        const Spectrum sp = build(vol, k, pad);
        const Image img = render(sp, b, m, 1.0, k);
        const auto [frac, peak] = ghosts(img, smoothed);
        csv.row("%d,%s,%s,%.2f,%d,%.4e,%.4e,%.4e", n, dr.name, k.c_str(), pad, sp.padded_dims()[0], frac, peak,
                nrmse(img, analytic, mask));
      }
  }
}

// ---------------------------------------------------------------- default method
// The measurement behind the default kernel (docs/results.md, "The default
// method"): per kernel at the default padding, the peak ghost of the head
// phantom 128^3 against the DTFT stand-in (kb8 @ pad 1.0, the interpolation
// error alone) in two geometries, M = N (the default fit of the volume) and
// M = 2N at s = 1 (a field of view wider than the period P = 160, the first
// replica inside the picture), front (0, 1, 0) and oblique (1, 0.7, 0.4);
//   ghost_peak_out = max |img - ref| where the smoothed projection is zero,
//   ghost_peak_all = max |img - ref| over the whole image, both / max ref;
// and the per-view cost: extract_slice + c2r synthesis of the 256^3 phantom
// into 256^2 (oblique, s = 1, one thread, median of `repeats`) over FFTW's
// bare c2r of the same M timed right before (the accuracy bench's unit).
void default_method_study(const std::string& dir, bool quick) {
  Csv csv(dir + "/default_method.csv",
          "kernel,pad,geometry,direction,M,ghost_peak_out,ghost_peak_all,nrmse_obj_analytic,view_over_c2r");
  const double pad = SpectrumOptions{}.pad;
  const std::vector<std::string> kernels = {"linear", "cubic", "bspline", "kb4", "kb5", "kb6",
                                            "es4",    "es5",   "es6",     "es7"};
  using Clock = std::chrono::steady_clock;
  const auto median_ms = [](std::vector<double> t) {
    std::sort(t.begin(), t.end());
    return t[t.size() / 2];
  };
  // Per-view cost, 256^3 -> 256^2 (the accuracy bench's unit and view).
  const int repeats = quick ? 3 : 9;
  std::vector<double> cost(kernels.size(), 0.0);
  {
    const int n = 256, m = 256;
    const Volume vol = voxelise_phantom({n, n, n});
    const ViewBasis b = make_view_basis({1, 0.7, 0.4});
    FftPlan c2r = FftPlan::c2r_2d(m, m, FftEffort::kMeasure, 1);
    AlignedVector<cfloat> in(size_t(m) * (m / 2 + 1), cfloat(1e-3f, 0.f)), scratch(in.size());
    AlignedVector<float> out(size_t(m) * m);
    for (size_t k = 0; k < kernels.size(); ++k) {
      const Spectrum sp = build(vol, kernels[k], pad);
      SliceRequest rq{b, m, 1.0, parse_kernel(kernels[k])};
      ImageSynthesiser synth(m);
      Image img;
      std::vector<double> tv, tc;
      for (int r = 0; r < 2 * repeats; ++r) {
        std::copy(in.begin(), in.end(), scratch.begin());
        const auto t0 = Clock::now();
        c2r.execute_c2r(scratch.data(), out.data());
        tc.push_back(ms_since(t0));
      }
      for (int r = 0; r < repeats; ++r) {
        const auto t0 = Clock::now();
        synth.synthesise(extract_slice(sp, rq, 1), img);
        tv.push_back(ms_since(t0));
      }
      cost[k] = median_ms(tv) / median_ms(tc);
    }
  }
  const int n = 128;
  const Volume vol = voxelise_phantom({n, n, n});
  const auto head = head_phantom();
  const Spectrum reference = build(vol, "kb8", 1.0);
  struct Dir {
    const char* name;
    Vec3 d;
  };
  struct Geometry {
    const char* name;
    int m;
  };
  for (const Geometry g : {Geometry{"fit", n}, Geometry{"wide", 2 * n}})
    for (const Dir& dr : {Dir{"front", {0, 1, 0}}, Dir{"oblique", {1, 0.7, 0.4}}}) {
      const ViewBasis b = make_view_basis(dr.d);
      const Image ref = render(reference, b, g.m, 1.0, "kb8");
      const Image smoothed = project_smoothed_phantom(head, vol.dims, b, g.m, 1.0);
      const Image analytic = project_phantom(head, vol.dims, b, g.m, 1.0);
      const auto mask = mask_above(analytic, 0.01);
      float mx = 0;
      for (float v : ref.pixels) mx = std::max(mx, v);
      for (size_t k = 0; k < kernels.size(); ++k) {
        const Spectrum sp = build(vol, kernels[k], pad);
        const Image img = render(sp, b, g.m, 1.0, kernels[k]);
        double out = 0, all = 0;
        for (size_t i = 0; i < img.pixels.size(); ++i) {
          const double e = std::abs(double(img.pixels[i]) - ref.pixels[i]);
          all = std::max(all, e);
          if (smoothed.pixels[i] == 0.f) out = std::max(out, e);
        }
        csv.row("%s,%.2f,%s,%s,%d,%.4e,%.4e,%.4e,%.2f", kernels[k].c_str(), pad, g.name, dr.name, g.m, out / mx,
                all / mx, nrmse(img, analytic, mask), cost[k]);
      }
    }
}

// ---------------------------------------------------------------- dishing
void dishing_study(const std::string& dir, bool quick) {
  Csv csv(dir + "/stability_dishing.csv", "N,kernel,pad,P,column,t,ratio,model");
  const int n = 128, side = n * 4 / 5, m = 2 * n;
  Volume cube;
  cube.dims = {n, n, n};
  cube.data.assign(cube.voxel_count(), 0.f);
  const int lo = n / 2 - side / 2, hi = lo + side;
  for (int k = lo; k < hi; ++k)
    for (int j = lo; j < hi; ++j)
      for (int i = lo; i < hi; ++i) cube.at(i, j, k) = 1.f;
  const ViewBasis b = make_view_basis({1, 0, 0});
  const std::vector<std::string> kernels = {"nearest", "linear", "cubic", "bspline", "kb6", "linear+pre",
                                            "cubic+pre"};
  for (double pad : quick ? kPadsQuick : kPadsFull)
    for (const std::string& k : kernels) {
      const Spectrum sp = build(cube, k, pad);
      const Image img = render(sp, b, m, 1.0, k);
      const KernelSpec spec = parse_kernel(k);
      const int P = sp.padded_dims()[1];
      // Along +x the image axes are u = -y (or +y) and v: the central row
      // r = M/2 crosses the cube's middle; the voxel sum there is `side`.
      const int sign_u = b.u.y > 0 ? 1 : -1;  // u = -y for this view
      for (int c = 0; c < m; ++c) {
        const int j = n / 2 + sign_u * (c - m / 2);  // voxel row under pixel c
        const double ref = (j >= lo && j < hi) ? side : 0.0;
        if (ref == 0) continue;
        const double t = double(c - m / 2) / P;
        const double model = kernel_transfer(spec, t) * spatial_weight(spec, t);
        csv.row("%d,%s,%.2f,%d,%d,%.5f,%.6f,%.6f", n, k.c_str(), pad, P, c, t, img.at(c, m / 2) / ref, model);
      }
    }
}

std::vector<Ellipsoid> transformed_head(double scale, Vec3 shift) {
  std::vector<Ellipsoid> e = head_phantom();
  for (Ellipsoid& x : e) {
    x.a *= scale;
    x.b *= scale;
    x.c *= scale;
    x.x0 = x.x0 * scale + shift.x;
    x.y0 = x.y0 * scale + shift.y;
    x.z0 = x.z0 * scale + shift.z;
  }
  return e;
}

// ---------------------------------------------------------------- levels
// Full L x L complex arrays, index k2 * L + k1 (k1 the column frequency).
using Full = std::vector<cdouble>;

Full full_from_half(const HalfSpectrum& h) {
  const int L = h.size();
  Full f(size_t(L) * L);
  for (int k2 = 0; k2 < L; ++k2)
    for (int k1 = 0; k1 < L; ++k1) f[size_t(k2) * L + k1] = cdouble(h.full(k1, k2));
  return f;
}

HalfSpectrum half_from_full(const Full& f, int L) {
  HalfSpectrum h(L);
  for (int k2 = 0; k2 < L; ++k2)
    for (int k1 = 0; k1 <= L / 2; ++k1) h(k1, k2) = cfloat(f[size_t(k2) * L + k1]);
  return h;
}

struct Bank {  // M-length DFT tables in double
  int m = 0;
  std::vector<cdouble> h, g, hd, gd;
};

Bank exact_bank(Wavelet w, int m) {
  const FilterTables t = make_filter_tables(w, m);
  return {m, t.h, t.g, t.h_dual, t.g_dual};
}

// spline2 with the paper's 41-tap truncated duals.
Bank truncated_spline_bank(int m) {
  Bank b = exact_bank(Wavelet::kSpline2, m);
  const FilterTaps taps = filter_taps(Wavelet::kSpline2, 41);
  b.hd = filter_dft(taps.h_dual, m);
  b.gd = filter_dft(taps.g_dual, m);
  return b;
}

struct Decomposition {
  Full approx;                              // A_J, size M / 2^J
  std::vector<std::array<Full, 3>> details;  // level j at [j - 1]
};

// A_{j+1} = D(conj(F1(k1) F2(k2)) A_j), F = H~ or G~ sampled every 2^j.
Decomposition decompose(const Full& a0, const Bank& bank, int levels) {
  Decomposition out;
  Full a = a0;
  for (int j = 0; j < levels; ++j) {
    const int L = bank.m >> j, half = L / 2, stride = 1 << j;
    auto filt = [&](bool high, int k) { return high ? bank.gd[size_t(stride) * k % bank.m] : bank.hd[size_t(stride) * k % bank.m]; };
    std::array<Full, 4> next;
    for (int band = 0; band < 4; ++band) {
      const bool high1 = band == 1 || band == 3, high2 = band == 2 || band == 3;
      Full& y = next[band];
      y.assign(size_t(half) * half, 0.0);
      for (int k2 = 0; k2 < L; ++k2) {
        const cdouble f2 = std::conj(filt(high2, k2));
        for (int k1 = 0; k1 < L; ++k1)
          y[size_t(k2 % half) * half + (k1 % half)] += 0.25 * std::conj(filt(high1, k1)) * f2 * a[size_t(k2) * L + k1];
      }
    }
    out.details.push_back({next[1], next[2], next[3]});
    a = std::move(next[0]);
  }
  out.approx = std::move(a);
  return out;
}

// Nonpyramidal contribution of one band of level j at full resolution:
// B[k mod L_j] F1[k1] F2[k2], F = Phi_j or Psi_j.
void add_band(Full& acc, const Full& band, const Bank& bank, int level, bool high1, bool high2) {
  const int M = bank.m, L = M >> level;
  std::vector<cdouble> phi(M, 1.0), psi(M, 1.0);
  for (int k = 0; k < M; ++k) {
    for (int i = 0; i < level - 1; ++i) phi[k] *= bank.h[(size_t(1) << i) * k % M];
    psi[k] = phi[k] * bank.g[(size_t(1) << (level - 1)) * k % M];
    phi[k] *= bank.h[(size_t(1) << (level - 1)) * k % M];
  }
  for (int k2 = 0; k2 < M; ++k2) {
    const cdouble f2 = high2 ? psi[k2] : phi[k2];
    for (int k1 = 0; k1 < M; ++k1)
      acc[size_t(k2) * M + k1] += band[size_t(k2 % L) * L + (k1 % L)] * (high1 ? psi[k1] : phi[k1]) * f2;
  }
}

// Real image of a full M x M spectrum: Re(inverse DFT) / M^2.
Image image_of(const Full& spec, int m) {
  const FftPlan plan = FftPlan::c2c_2d(m, m, +1, FftEffort::kEstimate);
  AlignedVector<cfloat> in(spec.size()), out(spec.size());
  for (size_t i = 0; i < spec.size(); ++i) in[i] = cfloat(spec[i]);
  plan.execute_c2c(in.data(), out.data());
  Image img(m, m);
  for (size_t i = 0; i < spec.size(); ++i) img.pixels[i] = out[i].real() / (double(m) * m);
  return img;
}

Full spectrum_of(const Image& img) {
  const int m = img.width;
  const FftPlan plan = FftPlan::c2c_2d(m, m, -1, FftEffort::kEstimate);
  AlignedVector<cfloat> in(size_t(m) * m), out(in.size());
  for (size_t i = 0; i < in.size(); ++i) in[i] = cfloat(img.pixels[i], 0.f);
  plan.execute_c2c(in.data(), out.data());
  return Full(out.begin(), out.end());
}

Image crop(const Image& img, int x0, int y0, int m) {
  Image out(m, m);
  for (int r = 0; r < m; ++r)
    for (int c = 0; c < m; ++c) out.at(c, r) = img.at(c + x0, r + y0);
  return out;
}

Image approximation_image(const Full& a0, const Bank& bank, int levels) {
  const Decomposition d = decompose(a0, bank, levels);
  Full acc(a0.size(), 0.0);
  add_band(acc, d.approx, bank, levels, false, false);
  return image_of(acc, bank.m);
}

// The slice of a phantom (head, or the head at half size: a margin of a
// quarter of the image on every side) and its 8M zero-padded spectrum.
struct LevelInput {
  HalfSpectrum a0h;
  Full a0, p0;
  Image image;
};

// A_0 of the n^3 voxelisation of `ellipsoids`, cubic @ 20 %, seen along +x
// into n x n at s = 1: the slice the level and quantisation studies use.
HalfSpectrum axis_slice(const std::vector<Ellipsoid>& ellipsoids, int n) {
  const Spectrum sp = build(voxelise_phantom(ellipsoids, {n, n, n}), "cubic", 0.2);
  SliceRequest rq;
  rq.basis = make_view_basis({1, 0, 0});
  rq.size = n;
  rq.pixel = 1.0;
  rq.kernel = parse_kernel("cubic");
  return extract_slice(sp, rq);
}

LevelInput level_input(const std::vector<Ellipsoid>& ellipsoids, int n) {
  LevelInput in;
  in.a0h = axis_slice(ellipsoids, n);
  in.a0 = full_from_half(in.a0h);
  in.image = image_of(in.a0, n);
  const int q = 8 * n, off = 2 * n;
  Image padded(q, q);
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < n; ++c) padded.at(c + off, r + off) = in.image.at(c, r);
  in.p0 = spectrum_of(padded);
  return in;
}

void levels_study(const std::string& dir, bool quick) {
  Csv csv(dir + "/stability_levels.csv",
          "wavelet,M,J,support,reach,max_levels,refused,ref_wraps,wrap_nrmse,wrap_nrmse_small,approx_nrmse,final_nrmse,"
          "final_q_nrmse,engine_diff");
  const int n = quick ? 128 : 256, m = n;
  const int q = 8 * m, off = 2 * m;
  const LevelInput head = level_input(head_phantom(), n);
  const LevelInput small = level_input(transformed_head(0.5, {0, 0, 0}), n);
  const Full& a0 = head.a0;
  const Image& image = head.image;
  const int jmax = static_cast<int>(std::lround(std::log2(m))) - 1;
  struct Case {
    std::string name;
    Wavelet wavelet;
    bool truncated;
  };
  const std::vector<Case> cases = {{"haar", Wavelet::kHaar, false},
                                   {"spline2", Wavelet::kSpline2, false},
                                   {"spline2_41", Wavelet::kSpline2, true},
                                   {"cdf97", Wavelet::kCdf97, false}};
  for (const Case& cs : cases) {
    const Bank bank = cs.truncated ? truncated_spline_bank(m) : exact_bank(cs.wavelet, m);
    const Bank big = cs.truncated ? truncated_spline_bank(q) : exact_bank(cs.wavelet, q);
    const int support = filter_support(cs.wavelet), allowed = max_levels(cs.wavelet, m);
    for (int J = 1; J <= jmax; ++J) {
      const Image approx = approximation_image(a0, bank, J);
      const Image approx_ref = crop(approximation_image(head.p0, big, J), off, off, m);
      const Image approx_small = approximation_image(small.a0, bank, J);
      const Image approx_small_ref = crop(approximation_image(small.p0, big, J), off, off, m);
      // Full reconstruction from all bands, exact and quantised.
      const Decomposition d = decompose(a0, bank, J);
      Full acc(a0.size(), 0.0), acc_q(a0.size(), 0.0);
      add_band(acc, d.approx, bank, J, false, false);
      add_band(acc_q, full_from_half(dequantise_band(quantise_band(half_from_full(d.approx, m >> J), J,
                                                                   BandKind::kApproximation))),
               bank, J, false, false);
      for (int j = 1; j <= J; ++j)
        for (int b = 0; b < 3; ++b) {
          const bool h1 = b == 0 || b == 2, h2 = b == 1 || b == 2;
          add_band(acc, d.details[j - 1][b], bank, j, h1, h2);
          const QuantisedBand qb =
              quantise_band(half_from_full(d.details[j - 1][b], m >> j), j, static_cast<BandKind>(b + 1));
          add_band(acc_q, full_from_half(dequantise_band(qb)), bank, j, h1, h2);
        }
      const Image final_image = image_of(acc, m), final_q = image_of(acc_q, m);
      double engine_diff = -1;
      if (J <= allowed && !cs.truncated) {
        const WaveletBands wb = fourier_wavelet_decompose(head.a0h, make_filter_bank(cs.wavelet, m), J);
        const Full e = full_from_half(wb.approximation);
        double diff = 0, mx = 0;
        for (size_t i = 0; i < e.size(); ++i) {
          diff = std::max(diff, std::abs(e[i] - d.approx[i]));
          mx = std::max(mx, std::abs(d.approx[i]));
        }
        engine_diff = diff / mx;
      }
      const int reach = approximation_reach(cs.wavelet, J);
      const bool ref_wraps = m + 2 * reach > q;
      csv.row("%s,%d,%d,%d,%d,%d,%d,%d,%.4e,%.4e,%.4e,%.4e,%.4e,%.3e", cs.name.c_str(), m, J, support, reach, allowed,
              J > allowed ? 1 : 0, ref_wraps ? 1 : 0, nrmse(approx, approx_ref),
              nrmse(approx_small, approx_small_ref), nrmse(approx, image), nrmse(final_image, image),
              nrmse(final_q, image), engine_diff);
    }
  }
}

// ---------------------------------------------------------------- quantisation
void quant_bands_study(const std::string& dir, bool quick) {
  Csv csv(dir + "/stability_quant_bands.csv", "wavelet,M,J,level,band,rel_rms,rel_max,scale");
  const int n = quick ? 128 : 256;
  const HalfSpectrum a0 = axis_slice(head_phantom(), n);
  const char* names[] = {"A", "D1", "D2", "D3"};
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const int J = std::min(3, max_levels(w, n));
    const WaveletBands bands = fourier_wavelet_decompose(a0, make_filter_bank(w, n), J);
    auto measure = [&](const HalfSpectrum& band, int level, BandKind kind) {
      const QuantisedBand q = quantise_band(band, level, kind);
      const HalfSpectrum back = dequantise_band(q);
      double e2 = 0, f2 = 0, emax = 0, fmax = 0;
      for (size_t i = 0; i < band.count(); ++i) {
        const cfloat x = band.data()[i], y = back.data()[i];
        for (int c = 0; c < 2; ++c) {
          const double xc = c ? x.imag() : x.real(), e = (c ? y.imag() : y.real()) - xc;
          e2 += e * e;
          f2 += xc * xc;
          emax = std::max(emax, std::abs(e));
          fmax = std::max(fmax, std::abs(xc));
        }
      }
      csv.row("%s,%d,%d,%d,%s,%.4e,%.4e,%.4e", wavelet_name(w).c_str(), n, J, level, names[int(kind)],
              std::sqrt(e2 / f2), emax / fmax, q.scale);
    };
    measure(bands.approximation, J, BandKind::kApproximation);
    for (int j = J; j >= 1; --j)
      for (int b = 0; b < 3; ++b) measure(bands.details[j - 1][b], j, static_cast<BandKind>(b + 1));
  }
}

double dynamic_range(const Spectrum& sp) {
  std::mt19937 rng(7);
  const auto P = sp.padded_dims();
  double s2 = 0;
  const int count = 20000;
  for (int i = 0; i < count; ++i) {
    const int kx = std::uniform_int_distribution<int>(0, P[0] - 1)(rng);
    const int ky = std::uniform_int_distribution<int>(0, P[1] - 1)(rng);
    const int kz = std::uniform_int_distribution<int>(0, P[2] - 1)(rng);
    s2 += std::norm(sp.at(kx, ky, kz));
  }
  return std::abs(sp.at(0, 0, 0)) / std::sqrt(s2 / count);
}

void storage_study(const std::string& dir, const std::string& data_dir, bool quick) {
  Csv csv(dir + "/stability_storage.csv",
          "volume,direction,kernel,pad,storage,dynamic_range,bytes_held,nrmse_all,nrmse_obj,max_abs_rel");
  struct Input {
    std::string name;
    Volume volume;
  };
  std::vector<Input> inputs;
  inputs.push_back({"phantom", voxelise_phantom({quick ? 128 : 256, quick ? 128 : 256, quick ? 128 : 256})});
  const std::string ct = data_dir + "/cthead_stanford/CThead.nhdr";
  try {
    if (!data_dir.empty()) inputs.push_back({"cthead", read_volume(ct)});
  } catch (const Error& e) {
    std::fprintf(stderr, "stability: CT head skipped (%s)\n", e.what());
  }
  struct Dir {
    const char* name;
    Vec3 d;
  };
  const std::vector<Dir> dirs = {{"axis", {1, 0, 0}}, {"oblique", {1, 0.7, 0.4}}};
  for (const Input& in : inputs) {
    const int m = default_image_size(in.volume.dims, 0);
    const double s = finest_spacing(in.volume.spacing);
    for (const std::string& kernel : {std::string("cubic"), std::string("kb6")})
      for (double pad : {0.2, 1.0}) {
        if (quick && pad > 0.5) continue;
        const Spectrum reference = build(in.volume, kernel, pad);
        std::vector<Image> ref_images;
        for (const Dir& d : dirs) ref_images.push_back(render(reference, make_view_basis(d.d), m, s, kernel));
        for (SpectrumStorage st : {SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
          const Spectrum sp = build(in.volume, kernel, pad, st);
          const double range = dynamic_range(reference);
          for (size_t di = 0; di < dirs.size(); ++di) {
            const Image img = render(sp, make_view_basis(dirs[di].d), m, s, kernel);
            const Image& ref = ref_images[di];
            const auto mask = mask_above(ref, 0.01);
            const ImageErrors all = compare_images(img, ref);
            csv.row("%s,%s,%s,%.2f,%s,%.4e,%zu,%.4e,%.4e,%.4e", in.name.c_str(), dirs[di].name, kernel.c_str(), pad,
                    storage_name(st).c_str(), range, sp.bytes_held(), all.nrmse, nrmse(img, ref, mask),
                    all.max_abs / all.range);
          }
        }
      }
  }
}

// ---------------------------------------------------------------- placement
void placement_study(const std::string& dir, bool quick) {
  Csv csv(dir + "/stability_placement.csv",
          "case,dims,spacing,direction,kernel,pad,M,nrmse_obj,nrmse_obj_smooth,ghost_fraction,sum_rule_error");
  const int n = quick ? 64 : 128;
  struct Case {
    std::string name;
    std::vector<Ellipsoid> ellipsoids;
    std::array<int, 3> dims;
    std::array<double, 3> spacing;
    std::array<int, 3> analytic_dims;  // grid whose phantom mapping equals the world object
    bool smooth_isotropic;
  };
  const std::vector<Case> cases = {
      {"centred", head_phantom(), {n, n, n}, {1, 1, 1}, {n, n, n}, true},
      {"shifted", transformed_head(1.0, {0.25, 0.0, 0.08}), {n, n, n}, {1, 1, 1}, {n, n, n}, true},
      {"filling", transformed_head(1.08, {0, 0, 0}), {n, n, n}, {1, 1, 1}, {n, n, n}, true},
      {"small", transformed_head(0.5, {0, 0, 0}), {n, n, n}, {1, 1, 1}, {n, n, n}, true},
      {"noncubic", head_phantom(), {n, n * 3 / 4, n / 2}, {1, 1, 1}, {n, n * 3 / 4, n / 2}, true},
      {"anisotropic", head_phantom(), {n, n, n / 2}, {1, 1, 2}, {n, n, n}, false},
  };
  struct Dir {
    const char* name;
    Vec3 d;
  };
  const std::vector<Dir> dirs = {{"axis_x", {1, 0, 0}},           {"near_x_1e-3", {1, 1e-3, 5e-4}},
                                 {"near_x_0.05", {1, 0.05, 0.02}}, {"oblique", {1, 0.7, 0.4}},
                                 {"diagonal", {1, 1, 1}},          {"near_z", {0.05, 0.02, 1}}};
  struct Method {
    const char* kernel;
    double pad;
  };
  const std::vector<Method> methods = {{"cubic", 0.2}, {"kb6", 0.2}, {"linear", 1.0}};
  for (const Case& cs : cases) {
    Volume vol = voxelise_phantom(cs.ellipsoids, cs.dims);
    vol.spacing = cs.spacing;
    double voxel_sum = 0;
    for (float v : vol.data) voxel_sum += v;
    voxel_sum *= vol.voxel_volume();
    const int m = default_image_size(vol.dims, 0);
    const double s = finest_spacing(vol.spacing);
    for (const Method& me : methods) {
      const Spectrum sp = build(vol, me.kernel, me.pad);
      for (const Dir& dr : dirs) {
        const ViewBasis b = make_view_basis(dr.d);
        const Image img = render(sp, b, m, s, me.kernel);
        const Image analytic = project_phantom(cs.ellipsoids, cs.analytic_dims, b, m, s);
        const auto mask = mask_above(analytic, 0.01);
        double smooth = -1;
        if (cs.smooth_isotropic)
          smooth = nrmse(img, project_smoothed_phantom(cs.ellipsoids, cs.analytic_dims, b, m, s), mask);
        double pixel_sum = 0;
        for (float v : img.pixels) pixel_sum += v;
        pixel_sum *= s * s;
        char dims[64], spacing[64];
        std::snprintf(dims, sizeof dims, "%dx%dx%d", cs.dims[0], cs.dims[1], cs.dims[2]);
        std::snprintf(spacing, sizeof spacing, "%gx%gx%g", cs.spacing[0], cs.spacing[1], cs.spacing[2]);
        csv.row("%s,%s,%s,%s,%s,%.2f,%d,%.4e,%.4e,%.4e,%.3e", cs.name.c_str(), dims, spacing, dr.name, me.kernel,
                me.pad, m, nrmse(img, analytic, mask), smooth, ghosts(img, analytic).first,
                std::abs(pixel_sum - voxel_sum) / voxel_sum);
      }
    }
  }
}

int run(int argc, char** argv) {
  bool quick = false;
  std::string out = ".", data, only;
  CLI::App app{"fwvr-stability-bench: failure modes, edge cases and the default-method study.",
               "fwvr-stability-bench"};
  setup_app(app);
  app.add_flag("--quick", quick, "Smoke run");
  app.add_option("--out-dir", out, "Output folder")->type_name("DIR");
  app.add_option("--data-dir", data, "Folder with the real volumes (default: none)")->type_name("DIR");
  app.add_option("--only", only, "Run that step alone")
      ->check(CLI::IsMember({"levels", "quant_bands", "dishing", "aliasing", "default_method", "storage", "placement"}));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  init_fft();
  auto step = [&](const char* name, auto fn) {
    if (!only.empty() && only != name) return;
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    std::fprintf(stderr, "stability: %s done in %.1f s\n", name,
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  };
  step("levels", [&] { levels_study(out, quick); });
  step("quant_bands", [&] { quant_bands_study(out, quick); });
  step("dishing", [&] { dishing_study(out, quick); });
  step("aliasing", [&] { aliasing_study(out, quick); });
  step("default_method", [&] { default_method_study(out, quick); });
  step("storage", [&] { storage_study(out, data, quick); });
  step("placement", [&] { placement_study(out, quick); });
  return 0;
}

}  // namespace
}  // namespace fwvr

int main(int argc, char** argv) { return fwvr::run_program("fwvr-stability-bench", fwvr::run, argc, argv); }
