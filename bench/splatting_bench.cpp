// Wavelet splatting (WS) against Fourier-wavelet volume rendering (FWVR): the
// paper's Tables III / IV as ratios measured in one run, same machine, same
// thread count, same views and image sizes.
//
// Per dataset (phantom 64/128/256, the Stanford CT head and the T1 MR when
// present in --data), wavelet (haar, spline2) and depth J (2, 3):
//   FWVR per view: stage "approx" = extract_slice + FWD to depth J +
//     nonpyramidal add of A_J + c2r IFFT; stage "detail_j" = nonpyramidal add
//     of D1..D3 of level j + IFFT (the progressive client, unquantised);
//   WS per view: stage "footprints" = the 8 analytic prototype footprints;
//     "approx" = splat A_J; "detail_j" = splat the 7 detail subbands of level j.
//   "total" = sum of the stages (WS includes the footprints).
// Each ms is the median over the views. ratio_ws_over_fwvr = WS ms / FWVR ms
// of the same stage (total against total). nrmse_vs_reference: the
// cumulative image of that stage against project_smoothed_phantom (phantom)
// or against the final FWVR image (real data, no analytic reference).
// Image size M = the largest dimension rounded up to 2^J, pixel = smallest spacing.
// Preprocessing (3-D FFT, 3-D DWT) and memory go to stderr.
//
// CSV on stdout:
//   dataset,N,wavelet,levels,method,stage,ms,nonzero_coefficients,ratio_ws_over_fwvr,nrmse_vs_reference
//
// Flags: --data DIR (default /work/shared/data), --quick (phantom 64/128, J = 2,
// one view), --views K (default 3), --threads T (default 1),
// --zero-tolerance X (drop |c| <= X max|voxel|, default 0: exact zeros only).

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "common/cli.h"
#include "bench/baselines/wavelet_splatting.h"
#include "client/progressive_image.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/timing.h"
#include "render/image_metrics.h"
#include "server/phantom.h"
#include "server/volume_io.h"
#include "server/fourier_wavelet_decomposition.h"
#include "render/offline_render.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

using namespace fwvr;

namespace {

using Clock = std::chrono::steady_clock;
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

struct Options {
  std::string data_dir = "/work/shared/data";
  bool quick = false;
  int views = 3;
  int threads = 1;
  double zero_tolerance = 0;
};

struct Dataset {
  std::string name;
  Volume volume;
  bool phantom = false;
};

struct StageTimes {
  std::vector<std::vector<double>> ms;  // [stage][view]
  std::vector<double> nrmse;            // [stage], last view
  std::vector<size_t> coefficients;     // [stage]
};

void row(const Dataset& ds, Wavelet w, int J, const char* method, const std::string& stage, double ms,
         long long nonzero, double ratio, double err) {
  std::printf("%s,%d,%s,%d,%s,%s,%.4f,", ds.name.c_str(), ds.volume.max_dim(), wavelet_name(w).c_str(), J,
              method, stage.c_str(), ms);
  if (nonzero >= 0) std::printf("%lld", nonzero);
  std::printf(",");
  if (ratio >= 0) std::printf("%.3f", ratio);
  std::printf(",");
  if (err >= 0) std::printf("%.5f", err);
  std::printf("\n");
  std::fflush(stdout);
}

void run_case(const Dataset& ds, const Spectrum& spectrum, Wavelet w, int J, const Options& opt) {
  const Volume& vol = ds.volume;
  const int M = default_image_size(vol.dims, J);
  const double pixel = finest_spacing(vol.spacing);
  const std::vector<Vec3> directions = {{1.0, 0.6, 0.35}, {0.3, 1.0, 0.5}, {-0.5, 0.4, 1.0}};
  const int views = std::min<int>(opt.views, directions.size());

  // FWVR refuses depths whose filtered levels are shorter than the filter
  // (spline2's 41 taps: M / 2^(J-1) >= 41); then only WS rows are written.
  const bool fwvr_ok = J <= max_levels(w, M);
  if (!fwvr_ok)
    std::fprintf(stderr, "%s N=%d %s J=%d: FWVR refuses this depth at M=%d; WS only\n", ds.name.c_str(),
                 vol.max_dim(), wavelet_name(w).c_str(), J, M);
  const FilterBank bank = make_filter_bank(w, M);
  ProgressiveImage progressive(bank, fwvr_ok ? J : 1, FftEffort::kMeasure);
  SliceRequest req;
  req.size = M;
  req.pixel = pixel;
  req.kernel = spectrum.options().kernel;

  WaveletSplattingOptions wo;
  wo.wavelet = w;
  wo.levels = J;
  wo.threads = opt.threads;
  float peak = 0;
  for (float x : vol.data) peak = std::max(peak, std::abs(x));
  wo.zero_tolerance = opt.zero_tolerance * peak;
  const WaveletSplatter ws(vol, wo);
  std::fprintf(stderr, "%s N=%d %s J=%d: WS preprocessing %.0f ms, %zu non-zero of %zu (%.1f %% zero), %.1f MB; "
               "FVR spectrum %.1f MB\n", ds.name.c_str(), vol.max_dim(), wavelet_name(w).c_str(), J,
               ws.preprocessing_ms(), ws.nonzero_count(), ws.dense_count(),
               100.0 * (1.0 - double(ws.nonzero_count()) / ws.dense_count()), ws.memory_bytes() / 1e6,
               spectrum.bytes_held() / 1e6);

  StageTimes fw, sp;
  fw.ms.assign(J + 1, {});
  sp.ms.assign(J + 2, {});  // footprints + J + 1 stages
  fw.nrmse.assign(J + 1, -1);
  sp.nrmse.assign(J + 1, -1);
  sp.coefficients.assign(J + 1, 0);
  for (int view = 0; view < views; ++view) {
    req.basis = make_view_basis(directions[view]);
    // FWVR, progressive.
    std::vector<Image> fw_images;
    auto t0 = Clock::now();
    if (fwvr_ok) {
    progressive.reset();
    t0 = Clock::now();
    const HalfSpectrum a0 = extract_slice(spectrum, req, opt.threads);
    const WaveletBands bands = fourier_wavelet_decompose(a0, bank, J);
    progressive.add(J, BandKind::kApproximation, bands.approximation);
    fw_images.push_back(progressive.image());
    fw.ms[0].push_back(ms_since(t0));
    for (int j = J; j >= 1; --j) {
      t0 = Clock::now();
      for (int k = 0; k < 3; ++k) progressive.add(j, static_cast<BandKind>(k + 1), bands.details[j - 1][k]);
      fw_images.push_back(progressive.image());
      fw.ms[J - j + 1].push_back(ms_since(t0));
    }
    }
    // WS, progressive.
    const SplatResult res = ws.render(req.basis, M, pixel, opt.threads);
    sp.ms[0].push_back(res.footprint_ms);
    for (int s = 0; s <= J; ++s) {
      sp.ms[s + 1].push_back(res.stages[s].ms);
      sp.coefficients[s] = res.stages[s].coefficients;
    }
    if (view == views - 1) {
      const Image reference =
          ds.phantom ? project_smoothed_phantom(head_phantom(), vol.dims, req.basis, M, pixel)
                     : (fwvr_ok ? fw_images.back() : res.image());
      for (int s = 0; s <= J; ++s) {
        if (ds.phantom && fwvr_ok) fw.nrmse[s] = nrmse(fw_images[s], reference);
        sp.nrmse[s] = nrmse(res.stages[s].image, reference);
      }
    }
  }
  const auto stage_name = [&](int s) { return s == 0 ? std::string("approx") : "detail_" + std::to_string(J - s + 1); };
  double fw_total = 0, sp_total = median(sp.ms[0]);
  std::vector<double> fw_med(J + 1);
  for (int s = 0; s <= J; ++s) fw_total += (fw_med[s] = median(fw.ms[s]));
  if (fwvr_ok) {
    for (int s = 0; s <= J; ++s) row(ds, w, J, "fwvr", stage_name(s), fw_med[s], -1, -1, fw.nrmse[s]);
    row(ds, w, J, "fwvr", "total", fw_total, -1, -1, fw.nrmse[J]);
  }
  const auto ratio = [&](double ws_ms, double fw_ms) { return fwvr_ok ? ws_ms / fw_ms : -1.0; };
  row(ds, w, J, "ws", "footprints", median(sp.ms[0]), -1, ratio(median(sp.ms[0]), fw_total), -1);
  for (int s = 0; s <= J; ++s) {
    const double m = median(sp.ms[s + 1]);
    sp_total += m;
    row(ds, w, J, "ws", stage_name(s), m, static_cast<long long>(sp.coefficients[s]), ratio(m, fw_med[s]), sp.nrmse[s]);
  }
  row(ds, w, J, "ws", "total", sp_total, static_cast<long long>(ws.nonzero_count()), ratio(sp_total, fw_total), sp.nrmse[J]);
}

}  // namespace

int run_bench(int argc, char** argv) {
    Options opt;
    CLI::App app{"fwvr-splatting-bench: wavelet splatting against Fourier-wavelet volume rendering, CSV on stdout.",
                 "fwvr-splatting-bench"};
    setup_app(app);
    app.add_option("--data", opt.data_dir, "Folder with the real volumes")->type_name("DIR");
    app.add_flag("--quick", opt.quick, "Smoke run: 64^3 and 128^3 phantoms, J = 2, one view");
    app.add_option("--views", opt.views, "Views per case")->check(CLI::Range(1, 10000));
    app.add_option("--threads", opt.threads, "Threads")->check(CLI::Range(1, 256));
    app.add_option("--zero-tolerance", opt.zero_tolerance, "Splat coefficients at most this large are dropped")
        ->check(kFinite)->check(CLI::Range(0.0, 1e30));
    if (const auto code = parse_command_line(app, argc, argv)) return *code;
    if (opt.quick) opt.views = 1;
    init_fft();
    std::vector<Dataset> datasets;
    for (int n : opt.quick ? std::vector<int>{64, 128} : std::vector<int>{64, 128, 256})
      datasets.push_back({"phantom", voxelise_phantom({n, n, n}), true});
    if (!opt.quick) {
      for (const char* rel : {"cthead_stanford/CThead.nhdr", "chris_t1_mr/chris_t1.nii.gz"}) {
        const std::string path = opt.data_dir + "/" + rel;
        if (!std::filesystem::exists(path)) {
          std::fprintf(stderr, "skipping %s (not found)\n", path.c_str());
          continue;
        }
        Volume v = read_volume(path);
        const std::string name = std::string(rel).find("cthead") != std::string::npos ? "ct_head" : "mr_t1";
        std::fprintf(stderr, "%s: %dx%dx%d, spacing %.3g,%.3g,%.3g\n", name.c_str(), v.dims[0], v.dims[1],
                     v.dims[2], v.spacing[0], v.spacing[1], v.spacing[2]);
        datasets.push_back({name, std::move(v), false});
      }
    }
    std::printf("dataset,N,wavelet,levels,method,stage,ms,nonzero_coefficients,ratio_ws_over_fwvr,nrmse_vs_reference\n");
    for (const Dataset& ds : datasets) {
      SpectrumOptions so;  // the paper's FWVR set-up: cubic interpolation, 20 % padding
      so.threads = opt.threads;
      const auto t0 = Clock::now();
      const Spectrum spectrum = Spectrum::build(ds.volume, so);
      std::fprintf(stderr, "%s N=%d: spectrum %.0f ms\n", ds.name.c_str(), ds.volume.max_dim(), ms_since(t0));
      for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2})
        for (int J : opt.quick ? std::vector<int>{2} : std::vector<int>{2, 3}) run_case(ds, spectrum, w, J, opt);
    }
    return 0;
}

int main(int argc, char** argv) { return run_program("fwvr-splatting-bench", run_bench, argc, argv); }
