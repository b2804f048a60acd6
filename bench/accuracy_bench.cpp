// fwvr-accuracy-bench: the accuracy side of the measured study (never run by
// ctest). For the head phantom (server/phantom.h) at N^3 rendered to N x N
// (pixel 1, the paper's doubling of the frequency step), over
//   kernel x premultiplication x padding x storage x size x direction,
// one row per configuration:
//   section "render": ms per view (extract_slice + c2r synthesis, median and
//     minimum of repeats, ONE thread: the machine is shared, and one thread
//     is what a server worker per session uses), the bare c2r of the same M
//     (FFTW_MEASURE, one thread) timed right before each row and the ratio
//     of the two medians; NRMSE (render/image_metrics.h: rms / range of the
//     reference) against
//       * the exact projection of the unsmoothed ellipsoids (project_phantom),
//       * the exact projection of the smoothed field the voxeliser samples
//         (project_smoothed_phantom): removes the smoothing, leaves the
//         voxel sampling along the ray and the interpolation,
//       * the DTFT of the voxel volume on the slice plane (kb8 at pad 1.0,
//         whose slice the oracle section puts at ~1e-6 of the exact DTFT):
//         the interpolation error alone, what the kernel/padding choice
//         controls; zero padding does not change the DTFT, so one reference
//         serves every pad;
//     each over the object (mask: analytic projection > 1 % of its maximum)
//     and over the whole image; spectrum bytes_held and preprocessing ms
//     (Spectrum::build, all threads, FFTW_ESTIMATE plans).
//   section "oracle": interpolation error alone. A 32^3 phantom, M = 32,
//     s = 1: every slice sample (Nyquist row/column excluded) against the
//     zero-padded DFT summed directly in double, as
//     tests/server/slice_extractor_test.cpp does; nrmse_all holds
//     sqrt(sum |A - A_exact|^2 / sum |A_exact|^2).
// Usage: fwvr-accuracy-bench [--csv PATH] [--quick] [--repeats R]

#include <algorithm>
#include <chrono>
#include <cmath>
#include <complex>
#include <cstdio>
#include <functional>
#include <numbers>
#include <string>
#include <vector>

#include "bench/csv.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "render/image_metrics.h"
#include "common/image_synthesis.h"
#include "common/parallel.h"
#include "common/timing.h"
#include "server/phantom.h"
#include "server/interpolation_kernel.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

namespace fwvr {
namespace {

using Clock = std::chrono::steady_clock;
using cdouble = std::complex<double>;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}


struct Direction {
  const char* name;
  Vec3 d;
};
const Direction kAxis{"axis", {1, 0, 0}};        // the paper's view
const Direction kOblique{"oblique", {1, 0.7, 0.4}};

struct Row {
  std::string section;
  int n = 0, m = 0;
  std::string direction, kernel;
  int premultiplied = 0;
  double pad = 0;
  std::string storage;
  int p = 0;
  double ms_view = 0, ms_view_min = 0, ms_slice = 0, ms_ifft = 0, ms_c2r = 0;
  double nrmse_obj = 0, nrmse_all = 0, nrmse_obj_smooth = 0, nrmse_all_smooth = 0;
  double nrmse_obj_dtft = 0, nrmse_all_dtft = 0;
  size_t bytes_held = 0;
  double pre_ms = 0;
};

class CsvWriter {
 public:
  explicit CsvWriter(const std::string& path)
      : csv_(path,
             "section,N,M,direction,kernel,premultiplied,pad,storage,P,ms_view,ms_view_min,ms_slice,ms_ifft,"
             "ms_c2r,ratio_c2r,nrmse_obj,nrmse_all,nrmse_obj_smooth,nrmse_all_smooth,nrmse_obj_dtft,"
             "nrmse_all_dtft,bytes_held,pre_ms") {}
  void write(const Row& r) {
    csv_.row("%s,%d,%d,%s,%s,%d,%.2f,%s,%d,%.4f,%.4f,%.4f,%.4f,%.4f,%.3f,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%zu,%.1f",
             r.section.c_str(), r.n, r.m, r.direction.c_str(), r.kernel.c_str(), r.premultiplied, r.pad,
             r.storage.c_str(), r.p, r.ms_view, r.ms_view_min, r.ms_slice, r.ms_ifft, r.ms_c2r,
             r.ms_c2r > 0 ? r.ms_view / r.ms_c2r : 0.0, r.nrmse_obj, r.nrmse_all, r.nrmse_obj_smooth,
             r.nrmse_all_smooth, r.nrmse_obj_dtft, r.nrmse_all_dtft, r.bytes_held, r.pre_ms);
  }

 private:
  CsvFile csv_;
};

// Bare FFTW c2r of an M x M image (FFTW_MEASURE, all threads): the unit every
// per-view time is divided by. Input re-copied untimed (c2r destroys it).
class BareC2r {
 public:
  explicit BareC2r(int m)
      : plan_(FftPlan::c2r_2d(m, m, FftEffort::kMeasure, 1)),
        in_(size_t(m) * (m / 2 + 1), cfloat(1e-3f, 0.f)),
        scratch_(in_.size()),
        out_(size_t(m) * m) {}
  double median_ms(int repeats) {
    std::vector<double> t;
    for (int r = 0; r < repeats; ++r) {
      std::copy(in_.begin(), in_.end(), scratch_.begin());
      const auto t0 = Clock::now();
      plan_.execute_c2r(scratch_.data(), out_.data());
      t.push_back(ms_since(t0));
    }
    return median(t);
  }

 private:
  FftPlan plan_;
  AlignedVector<cfloat> in_, scratch_;
  AlignedVector<float> out_;
};

struct References {
  ViewBasis basis;
  Image analytic, smoothed, dtft;
  std::vector<std::uint8_t> mask;
};

struct Plan {
  std::vector<int> sizes;
  std::vector<double> pads;
  std::vector<std::string> kernels;          // float storage
  std::vector<std::string> stored_kernels;   // int16 and half storage
  int repeats = 5;
};

// One spectrum per (size, pad, storage, spatial weight); every kernel that
// shares the weight is rendered from it.
void render_grid(const Plan& plan, CsvWriter& csv) {
  const int threads = default_thread_count();
  for (int n : plan.sizes) {
    const int m = n;
    const auto t_vox = Clock::now();
    const Volume vol = voxelise_phantom({n, n, n});
    std::fprintf(stderr, "accuracy: phantom %d^3 voxelised in %.0f ms\n", n, ms_since(t_vox));
    const std::vector<Ellipsoid> head = head_phantom();
    std::vector<std::pair<Direction, References>> refs;
    for (const Direction& dir : {kAxis, kOblique}) {
      References r;
      r.basis = make_view_basis(dir.d);
      r.analytic = project_phantom(head, vol.dims, r.basis, m, 1.0);
      r.smoothed = project_smoothed_phantom(head, vol.dims, r.basis, m, 1.0);
      r.mask = object_mask(r.analytic);
      refs.emplace_back(dir, std::move(r));
    }
    {
      SpectrumOptions o;
      o.pad = 1.0;
      o.kernel = parse_kernel("kb8");
      o.threads = threads;
      const Spectrum sp = Spectrum::build(vol, o);
      ImageSynthesiser synth(m);
      for (auto& [dir, ref] : refs) {
        SliceRequest rq;
        rq.basis = ref.basis;
        rq.size = m;
        rq.pixel = 1.0;
        rq.kernel = o.kernel;
        ref.dtft = synth.synthesise(extract_slice(sp, rq, threads));
      }
    }
    BareC2r c2r(m);
    ImageSynthesiser synth(m, FftEffort::kMeasure, 1);
    Image img(m, m);
    for (SpectrumStorage storage : {SpectrumStorage::kFloat32, SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
      const std::vector<std::string>& names =
          storage == SpectrumStorage::kFloat32 ? plan.kernels : plan.stored_kernels;
      std::vector<KernelSpec> kernels;
      for (const std::string& name : names) kernels.push_back(parse_kernel(name));
      for (double pad : plan.pads) {
        std::vector<bool> done(kernels.size(), false);
        for (size_t first = 0; first < kernels.size(); ++first) {
          if (done[first]) continue;
          SpectrumOptions o;
          o.pad = pad;
          o.storage = storage;
          o.kernel = kernels[first];
          o.threads = threads;
          SpectrumBuildStats stats;
          const auto t0 = Clock::now();
          const Spectrum sp = Spectrum::build(vol, o, &stats);
          const double pre_ms = ms_since(t0);
          for (size_t k = first; k < kernels.size(); ++k) {
            if (done[k] || !sp.supports(kernels[k])) continue;
            done[k] = true;
            for (const auto& [dir, ref] : refs) {
              SliceRequest rq;
              rq.basis = ref.basis;
              rq.size = m;
              rq.pixel = 1.0;
              rq.kernel = kernels[k];
              std::vector<double> t_slice, t_ifft, t_view;
              HalfSpectrum a0 = extract_slice(sp, rq, 1);  // warm caches and pages
              const double c2r_ms = c2r.median_ms(2 * plan.repeats);
              for (int r = 0; r < plan.repeats; ++r) {
                const auto s0 = Clock::now();
                a0 = extract_slice(sp, rq, 1);
                const auto s1 = Clock::now();
                synth.synthesise(a0, img);
                const auto s2 = Clock::now();
                t_slice.push_back(ms_between(s0, s1));
                t_ifft.push_back(ms_between(s1, s2));
                t_view.push_back(ms_between(s0, s2));
              }
              Row row;
              row.section = "render";
              row.n = n;
              row.m = m;
              row.direction = dir.name;
              row.kernel = kernel_name(kernels[k]);
              row.premultiplied = kernels[k].premultiply;
              row.pad = pad;
              row.storage = storage_name(storage);
              row.p = sp.padded_dims()[0];
              row.ms_view = median(t_view);
              row.ms_view_min = *std::min_element(t_view.begin(), t_view.end());
              row.ms_slice = median(t_slice);
              row.ms_ifft = median(t_ifft);
              row.ms_c2r = c2r_ms;
              row.nrmse_obj = nrmse(img, ref.analytic, ref.mask);
              row.nrmse_all = nrmse(img, ref.analytic);
              row.nrmse_obj_smooth = nrmse(img, ref.smoothed, ref.mask);
              row.nrmse_all_smooth = nrmse(img, ref.smoothed);
              row.nrmse_obj_dtft = nrmse(img, ref.dtft, ref.mask);
              row.nrmse_all_dtft = nrmse(img, ref.dtft);
              row.bytes_held = sp.bytes_held();
              row.pre_ms = pre_ms;
              csv.write(row);
            }
          }
        }
      }
    }
  }
}

// Interpolation error alone: extract_slice against the direct DFT of the
// zero-padded, centred volume (docs/method.md, "exactness oracle").
void oracle_grid(const Plan& plan, CsvWriter& csv) {
  constexpr int kN = 32;
  const int m = kN;
  const Volume vol = voxelise_phantom({kN, kN, kN});
  std::vector<KernelSpec> kernels;
  for (const std::string& name : plan.kernels) kernels.push_back(parse_kernel(name));
  for (double pad : plan.pads) {
    SpectrumOptions probe_options;
    probe_options.pad = pad;
    const std::array<int, 3> P = Spectrum::build(vol, probe_options).padded_dims();
    for (const Direction& dir : {kAxis, kOblique}) {
      const ViewBasis b = make_view_basis(dir.d);
      // exact[(m2 + M/2 - 1) * (M/2) + m1] = (-1)^(m1+m2) F(kappa(m)), F summed separably in double.
      std::vector<cdouble> exact;
      for (int m2 = -m / 2 + 1; m2 < m / 2; ++m2)
        for (int m1 = 0; m1 < m / 2; ++m1) {
          std::array<std::vector<cdouble>, 3> e;
          for (int i = 0; i < 3; ++i) {
            const double kap = P[i] * (m1 * b.u[i] + m2 * b.v[i]) / m;
            for (int t = 0; t < kN; ++t)
              e[i].push_back(std::polar(1.0, -2 * std::numbers::pi * kap * (t - kN / 2) / P[i]));
          }
          cdouble sum = 0;
          for (int k = 0; k < kN; ++k) {
            cdouble sy = 0;
            for (int j = 0; j < kN; ++j) {
              cdouble sx = 0;
              for (int i = 0; i < kN; ++i) sx += double(vol.at(i, j, k)) * e[0][i];
              sy += sx * e[1][j];
            }
            sum += sy * e[2][k];
          }
          exact.push_back(((m1 + m2) % 2 ? -1.0 : 1.0) * sum);
        }
      std::vector<bool> done(kernels.size(), false);
      for (size_t first = 0; first < kernels.size(); ++first) {
        if (done[first]) continue;
        SpectrumOptions o;
        o.pad = pad;
        o.kernel = kernels[first];
        const Spectrum sp = Spectrum::build(vol, o);
        for (size_t k = first; k < kernels.size(); ++k) {
          if (done[k] || !sp.supports(kernels[k])) continue;
          done[k] = true;
          SliceRequest rq;
          rq.basis = b;
          rq.size = m;
          rq.pixel = 1.0;
          rq.kernel = kernels[k];
          const HalfSpectrum a = extract_slice(sp, rq, 1);
          double e2 = 0, f2 = 0;
          size_t idx = 0;
          for (int m2 = -m / 2 + 1; m2 < m / 2; ++m2)
            for (int m1 = 0; m1 < m / 2; ++m1, ++idx) {
              const cdouble got = a(m1, (m2 + m) % m);
              e2 += std::norm(got - exact[idx]);
              f2 += std::norm(exact[idx]);
            }
          Row row;
          row.section = "oracle";
          row.n = kN;
          row.m = m;
          row.direction = dir.name;
          row.kernel = kernel_name(kernels[k]);
          row.premultiplied = kernels[k].premultiply;
          row.pad = pad;
          row.storage = "float";
          row.p = P[0];
          row.nrmse_all = std::sqrt(e2 / f2);
          row.bytes_held = sp.bytes_held();
          csv.write(row);
        }
      }
    }
  }
}

int run(int argc, char** argv) {
  bool quick = false;
  std::string csv_path;
  Plan plan;
  CLI::App app{"fwvr-accuracy-bench: error against time and memory of every kernel and storage.",
               "fwvr-accuracy-bench"};
  setup_app(app);
  app.add_flag("--quick", quick, "Smoke run: fewer repeats");
  app.add_option("--csv", csv_path, "CSV output (default: stdout)")->type_name("PATH");
  app.add_option("--repeats", plan.repeats, "Timing repeats")->check(CLI::Range(1, 1000))->default_str("9, 5 with --quick");
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  if (!app.count("--repeats")) plan.repeats = quick ? 5 : 9;

  // Premultiplication "where it makes sense": every kernel except nearest
  // (whose khat = sinc makes 1 / khat a pure edge boost with no gain).
  const std::vector<std::string> all_kernels = {
      "nearest", "linear", "linear+pre", "cubic", "cubic+pre", "bspline", "bspline+pre",
      "kb4",     "kb5",    "kb6",        "kb7",   "kb8",       "es4",     "es5",
      "es6",     "es7",    "es8",        "kb4-pre", "kb6-pre", "kb8-pre", "es4-pre", "es6-pre", "es8-pre"};
  if (quick) {
    plan.sizes = {128};
    plan.pads = {0.2, 1.0};
    plan.kernels = {"nearest", "linear", "linear+pre", "cubic", "cubic+pre", "bspline", "kb4", "kb6", "es6"};
    plan.stored_kernels = {"cubic", "kb6"};
  } else {
    plan.sizes = {128, 256};
    plan.pads = {0.0, 0.2, 0.5, 1.0};
    plan.kernels = all_kernels;
    plan.stored_kernels = {"linear", "cubic", "bspline", "kb6", "es6"};
  }
  init_fft();
  CsvWriter csv(csv_path);
  oracle_grid(plan, csv);
  render_grid(plan, csv);
  return 0;
}

}  // namespace
}  // namespace fwvr

int main(int argc, char** argv) { return fwvr::run_program("fwvr-accuracy-bench", fwvr::run, argc, argv); }
