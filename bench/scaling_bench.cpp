// fwvr-scaling-bench: per-view cost and accuracy of FVR against spatial ray
// casting as the volume grows (issue "measured study"); never run by ctest.
//
// For each N in 64, 96, 128, 192, 256, 384, 512 (up to --max-n): the head
// phantom voxelised at N^3 (server/phantom.h), one oblique view
// d = (1, 0.7, 0.4) (up +z), an N x N image with pixel 1 (the defaults of
// fwvr-render); at N = --upsampled-n (256) also a 2N x 2N image with pixel
// 1/2 (same field of view, finer pixels). Methods (one CSV row per method, N,
// image size and thread count; a new baseline adds rows, not columns):
//   ifft               FFTW's bare c2r of the M x M half spectrum (1 thread,
//                      FFTW_MEASURE), the unit of ratio_to_ifft;
//   fvr_cubic          extract_slice (Keys cubic, pad 0.2, float32 spectrum)
//                      + ImageSynthesiser (c2r, 1 thread, FFTW_MEASURE): one
//                      complete FVR view; threads = the extraction's;
//   fvr_cubic_drag     the same, 1 thread, but each run turns the view 3
//                      degrees about z (a drag), so caches hold no lines of
//                      the previous run's slice; no error columns;
//   raycast_trilinear  bench/baselines/ray_caster.h, trilinear, step 1/2 voxel.
// Columns:
//   method,N,threads,ms_per_view,ratio_to_ifft,nrmse_analytic,nrmse_smoothed,bytes_held,M,pixel,repeats
//   ms_per_view     median of `repeats` timed runs after one untimed run
//                   (the untimed run's image gives the errors and warms caches);
//   ratio_to_ifft   ms_per_view / the ifft row of the same M in this run;
//   nrmse_analytic  against project_phantom, the exact projection of the
//                   unsmoothed ellipsoids (what the image should show);
//   nrmse_smoothed  against project_smoothed_phantom, the exact projection of
//                   the field the voxels sample (the renderer's own error);
//                   empty above --smoothed-max-n (it costs ~300 analytic
//                   projections per pixel);
//   bytes_held      what the method keeps between views: the spectrum's
//                   bytes_held() for FVR, the float volume for ray casting,
//                   the c2r input, scratch and output for the ifft.
// Empty error fields mean "not an image of the phantom". Fitted exponents
// of ms_per_view against N (least squares of log ms on log N, M = N rows)
// go to stderr with the preprocessing times.
//
// Usage: fwvr-scaling-bench [--max-n N] [--repeats R] [--csv PATH]
//                           [--smoothed-max-n N] [--upsampled-n N]

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "bench/csv.h"
#include "common/cli.h"
#include "bench/baselines/ray_caster.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "render/image_metrics.h"
#include "common/image_synthesis.h"
#include "common/parallel.h"
#include "common/timing.h"
#include "server/phantom.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

namespace {

using namespace fwvr;
using Clock = std::chrono::steady_clock;

constexpr int kSizes[] = {64, 96, 128, 192, 256, 384, 512};

struct BenchOptions {
  int max_n = 512;
  int repeats = 5;            // timed runs per row (fewer when a run is slow, at least 3)
  double budget_ms = 4000;    // stop repeating once >= 3 runs took this long in total
  std::string csv_path;       // empty: stdout
  int smoothed_max_n = 256;
  int upsampled_n = 256;      // N at which a 2N x 2N image is rendered too
};


double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

// Median of timed runs of f; at least min(3, repeats), at most `repeats`,
// fewer than `repeats` once the budget is spent.
struct Timing {
  double ms = 0;
  int runs = 0;
};
Timing time_runs(const BenchOptions& o, const std::function<void()>& f) {
  std::vector<double> t;
  double total = 0;
  while (static_cast<int>(t.size()) < o.repeats) {
    const auto t0 = Clock::now();
    f();
    t.push_back(ms_since(t0));
    total += t.back();
    if (t.size() >= 3 && total > o.budget_ms) break;
  }
  return {median(t), static_cast<int>(t.size())};
}

struct Row {
  std::string method;
  int n = 0, threads = 0;
  double ms = 0, ratio = 0;
  double nrmse_analytic = -1, nrmse_smoothed = -1;  // < 0: empty field
  size_t bytes = 0;
  int m = 0;
  double pixel = 0;
  int repeats = 0;
};

class CsvWriter {
 public:
  explicit CsvWriter(const std::string& path)
      : csv_(path,
             "method,N,threads,ms_per_view,ratio_to_ifft,nrmse_analytic,nrmse_smoothed,bytes_held,M,pixel,repeats") {}

  void write(const Row& r) {
    auto opt = [](double x) {
      char buf[32] = "";
      if (x >= 0) std::snprintf(buf, sizeof buf, "%.6g", x);
      return std::string(buf);
    };
    csv_.row("%s,%d,%d,%.4f,%.4f,%s,%s,%zu,%d,%g,%d", r.method.c_str(), r.n, r.threads, r.ms, r.ratio,
             opt(r.nrmse_analytic).c_str(), opt(r.nrmse_smoothed).c_str(), r.bytes, r.m, r.pixel, r.repeats);
  }

 private:
  CsvFile csv_;
};

// Least-squares slope of log y against log x.
double fitted_exponent(const std::vector<std::pair<double, double>>& xy) {
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (auto [x, y] : xy) {
    const double lx = std::log(x), ly = std::log(y);
    sx += lx;
    sy += ly;
    sxx += lx * lx;
    sxy += lx * ly;
  }
  const double n = static_cast<double>(xy.size());
  return (n * sxy - sx * sy) / (n * sxx - sx * sx);
}

void run(const BenchOptions& o) {
  init_fft();
  const int all = default_thread_count();
  std::vector<int> thread_counts = {all};
  if (all > 1) thread_counts.push_back(1);
  const ViewBasis basis = make_view_basis({1, 0.7, 0.4});
  const auto ellipsoids = head_phantom();
  CsvWriter csv(o.csv_path);
  std::vector<Row> rows;
  auto emit = [&](const Row& r) {
    csv.write(r);
    rows.push_back(r);
  };
  std::fprintf(stderr, "# fwvr-scaling-bench: %d threads, view (1, 0.7, 0.4), repeats <= %d\n", all, o.repeats);

  for (int n : kSizes) {
    if (n > o.max_n) break;
    const std::array<int, 3> dims{n, n, n};
    auto t0 = Clock::now();
    const Volume volume = voxelise_phantom(dims);
    const double voxelise_ms = ms_since(t0);
    SpectrumOptions so;
    so.pad = 0.2;
    so.kernel = parse_kernel("cubic");
    so.threads = all;
    so.effort = FftEffort::kEstimate;  // preprocessing is not the subject here; MEASURE planning of 630^3 takes minutes
    t0 = Clock::now();
    const Spectrum spectrum = Spectrum::build(volume, so);
    const double build_ms = ms_since(t0);
    std::fprintf(stderr, "# N=%d: voxelise %.0f ms, spectrum build (P=%d) %.0f ms\n", n, voxelise_ms,
                 spectrum.padded_dims()[0], build_ms);

    std::vector<std::pair<int, double>> images = {{n, 1.0}};
    if (n == o.upsampled_n) images.push_back({2 * n, 0.5});
    for (auto [m, pixel] : images) {
      t0 = Clock::now();
      const Image exact = project_phantom(ellipsoids, dims, basis, m, pixel, 1, all);
      const double exact_ms = ms_since(t0);
      Image smooth;
      double smooth_ms = 0;
      if (n <= o.smoothed_max_n) {
        t0 = Clock::now();
        smooth = project_smoothed_phantom(ellipsoids, dims, basis, m, pixel, all);
        smooth_ms = ms_since(t0);
      }
      std::fprintf(stderr, "# N=%d M=%d: analytic projection %.0f ms, smoothed %.0f ms\n", n, m, exact_ms,
                   smooth_ms);
      auto errors = [&](Row& r, const Image& img) {
        r.nrmse_analytic = nrmse(img, exact);
        if (!smooth.pixels.empty()) r.nrmse_smoothed = nrmse(img, smooth);
      };

      // The unit: bare c2r of the same size, as ImageSynthesiser plans it.
      double ifft_ms = 0;
      {
        const FftPlan plan = FftPlan::c2r_2d(m, m, FftEffort::kMeasure, 1);
        AlignedVector<cfloat> in(static_cast<size_t>(m) * (m / 2 + 1), cfloat(0, 0)), scratch(in.size());
        AlignedVector<float> out(static_cast<size_t>(m) * m);
        std::vector<double> t;
        for (int r = 0; r < 4 * o.repeats + 1; ++r) {
          std::copy(in.begin(), in.end(), scratch.begin());  // c2r destroys its input
          const auto s = Clock::now();
          plan.execute_c2r(scratch.data(), out.data());
          if (r > 0) t.push_back(ms_since(s));  // first run warms
        }
        ifft_ms = median(t);
        Row row{"ifft", n, 1, ifft_ms, 1.0, -1, -1, (2 * in.size()) * sizeof(cfloat) + out.size() * sizeof(float),
                m, pixel, static_cast<int>(t.size())};
        emit(row);
      }

      // FVR: slice extraction + the one inverse FFT.
      ImageSynthesiser synth(m, FftEffort::kMeasure, 1);
      const SliceRequest request{basis, m, pixel, so.kernel};
      for (int threads : thread_counts) {
        Image img;
        auto view = [&] { synth.synthesise(extract_slice(spectrum, request, threads), img); };
        view();
        Row row{"fvr_cubic", n, threads, 0, 0, -1, -1, spectrum.bytes_held(), m, pixel, 0};
        errors(row, img);
        const Timing t = time_runs(o, view);
        row.ms = t.ms;
        row.ratio = t.ms / ifft_ms;
        row.repeats = t.runs;
        emit(row);
      }

      // FVR as in a drag: every run turns the view 3 degrees about z from
      // the last, so no run finds the previous run's spectrum lines in the
      // caches (fvr_cubic repeats one view, whose footprint in the spectrum,
      // ~6 cache lines per sample, stays in L3 at small N).
      {
        Image img;
        int turn = 0;
        auto view = [&] {
          const double a = (++turn) * 3.0 * std::numbers::pi / 180;
          const SliceRequest turned{make_view_basis({std::cos(a) - 0.7 * std::sin(a), std::sin(a) + 0.7 * std::cos(a), 0.4}),
                                    m, pixel, so.kernel};
          synth.synthesise(extract_slice(spectrum, turned, 1), img);
        };
        view();
        Row row{"fvr_cubic_drag", n, 1, 0, 0, -1, -1, spectrum.bytes_held(), m, pixel, 0};
        const Timing t = time_runs(o, view);
        row.ms = t.ms;
        row.ratio = t.ms / ifft_ms;
        row.repeats = t.runs;
        emit(row);
      }

      // Spatial ray casting.
      for (int threads : thread_counts) {
        RayCastOptions ro;
        ro.threads = threads;
        Image img = ray_cast(volume, basis, m, pixel, ro);
        Row row{"raycast_trilinear", n, threads, 0, 0, -1, -1, volume.data.size() * sizeof(float), m, pixel, 0};
        errors(row, img);
        const Timing t = time_runs(o, [&] { img = ray_cast(volume, basis, m, pixel, ro); });
        row.ms = t.ms;
        row.ratio = t.ms / ifft_ms;
        row.repeats = t.runs;
        emit(row);
      }
    }
  }

  // Exponents of the cost against N (image N x N), all N and N >= 128.
  std::map<std::pair<std::string, int>, std::vector<std::pair<double, double>>> series;
  for (const Row& r : rows)
    if (r.m == r.n) series[{r.method, r.threads}].push_back({double(r.n), r.ms});
  for (const auto& [key, xy] : series) {
    if (xy.size() < 2) continue;
    std::vector<std::pair<double, double>> big;
    for (auto [x, y] : xy) {
      if (x >= 128) big.push_back({x, y});
    }
    std::fprintf(stderr, "# fit %s threads=%d: ms ~ N^%.2f (all N)", key.first.c_str(), key.second,
                 fitted_exponent(xy));
    if (big.size() >= 2) std::fprintf(stderr, ", N^%.2f (N >= 128)", fitted_exponent(big));
    std::fprintf(stderr, "  [N^2 log N has local exponent %.2f at N = 256]\n", 2 + 1 / std::log(256.0));
  }
}

}  // namespace

int run_bench(int argc, char** argv) {
  BenchOptions o;
  CLI::App app{"fwvr-scaling-bench: per-view cost and NRMSE of FVR (cubic, pad 0.2) and trilinear ray casting "
               "for the head phantom at N = 64 .. 512; CSV columns documented in bench/scaling_bench.cpp.",
               "fwvr-scaling-bench"};
  setup_app(app);
  app.add_option("--max-n", o.max_n, "Largest phantom size N")->check(CLI::Range(64, 512));
  app.add_option("--repeats", o.repeats, "Timing repeats")->check(CLI::Range(1, 1000));
  app.add_option("--csv", o.csv_path, "CSV output (default: stdout)")->type_name("PATH");
  app.add_option("--smoothed-max-n", o.smoothed_max_n, "Largest N of the smoothed-phantom rows")
      ->check(CLI::Range(0, 512));
  app.add_option("--upsampled-n", o.upsampled_n, "N of the upsampled reference (0: none)")->check(CLI::Range(0, 512));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  run(o);
  return 0;
}

int main(int argc, char** argv) { return run_program("fwvr-scaling-bench", run_bench, argc, argv); }
