// fwvr-tolerance-bench: the tolerance rule (server/method_choice.h) against
// measurement (issue #14; never run by ctest). Volumes: two band-limited
// Gaussian volumes (server/gaussian_volume.h: anisotropic blobs on
// non-cubic grids with anisotropic spacing; reference = the exact
// projection), the head phantom 128^3 and the real volumes of the data folder
// (CMake's FWVR_DATA_DIR, or --data DIR; reference = kb8 at pad 1.0, the
// DTFT stand-in of docs/results.md). Views: `--views` random directions per
// volume (std::mt19937 seeded per volume), M = largest dimension, the fit.
//
// section "grid": every kernel of the rule x pad 0.2 / 0.5 / 1.0, float
//   (and half for es4 / es6 / es8 at pad 0.5): per row the model's predicted
//   error (c_f sum_i e_i + storage), the raw model sum_i e_i (the calibration
//   divides by it), the max-over-the-box bound, the achieved NRMSE (rms /
//   range over the object: reference > 1 % of its maximum; the worst of the
//   views), the measured storage error of the build, ms per view (extract +
//   c2r on one thread, its thread CPU time, median over views x repeats) and
//   the bare c2r of the same M (FFTW_MEASURE, one thread) timed right before.
// section "calibration": per kernel family the largest achieved / raw model
//   over the grid rows whose achieved error is at least 10x above the
//   floors (float rounding, and the reference's own predicted error): the
//   c_f that server/method_choice.cpp holds is this, rounded up.
// section "tolerance": eps = 1e-1 ... 1e-6 (decades and half decades) with
//   the memory limit of float at the largest grid pad (1.0) and pads up to it: the chosen
//   method (built and timed right then), its predicted and achieved error,
//   and the cheapest grid point whose achieved error meets eps (by ms per
//   view), with the ratio of the two times; refused tolerances with the
//   message's best reachable eps.
// Usage: fwvr-tolerance-bench [--csv PATH] [--quick] [--repeats R] [--views V]
//        [--data DIR] [--only NAME[,NAME...]] [--pads P[,P...]] (grid pads, and the
//        largest one bounds the rule: memory of float at it, pads up to it)
//        [--kernels K[,K...]] (grid kernels) [--tolerances E[,E...]]

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "common/image_synthesis.h"
#include "common/parallel.h"
#include "render/image_metrics.h"
#include "render/offline_render.h"
#include "server/field_of_view.h"
#include "server/gaussian_volume.h"
#include "server/method_choice.h"
#include "server/phantom.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"
#include "server/volume_io.h"

#ifndef FWVR_DATA_DIR
#define FWVR_DATA_DIR ""
#endif

namespace fwvr {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// Thread CPU time (ms): the views run on the calling thread (one thread),
// so time the machine's other work takes from us is not counted (this
// project's VMs are shared; wall times under load 15-20 were 10-100x off).
double thread_ms() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

struct TestVolume {
  std::string name;
  Volume volume;
  std::vector<GaussianBlob> blobs;  // empty: reference = kb8 @ pad 1.0
};

struct View {
  ViewBasis basis;
  Image reference;
  std::vector<std::uint8_t> mask;
};

// Bare c2r of M x M on one thread (FFTW_MEASURE): the time unit.
double bare_c2r_ms(int m, int repeats) {
  const FftPlan plan = FftPlan::c2r_2d(m, m, FftEffort::kMeasure, 1);
  AlignedVector<cfloat> in(size_t(m) * (m / 2 + 1), cfloat(1e-3f, 0.f)), scratch(in.size());
  AlignedVector<float> out(size_t(m) * m);
  std::vector<double> t;
  for (int r = 0; r < repeats; ++r) {
    std::copy(in.begin(), in.end(), scratch.begin());
    const double t0 = thread_ms();
    plan.execute_c2r(scratch.data(), out.data());
    t.push_back(thread_ms() - t0);
  }
  return median(t);
}

struct Measured {
  double achieved = 0;  // worst NRMSE over the views
  double ms_view = 0;   // median over views x repeats, one thread
  double storage_error = 0;
  double build_ms = 0;
  size_t bytes = 0;
};

Spectrum build(const Volume& v, const KernelSpec& k, double pad, SpectrumStorage storage, double* ms) {
  SpectrumOptions o;
  o.pad = pad;
  o.kernel = k;
  o.storage = storage;
  o.threads = default_thread_count();
  const auto t0 = Clock::now();
  Spectrum s = Spectrum::build(v, o);
  if (ms) *ms = ms_since(t0);
  return s;
}

Measured measure(const TestVolume& tv, const std::vector<View>& views, int m, double pixel, const KernelSpec& k,
                 double pad, SpectrumStorage storage, int repeats) {
  Measured r;
  const Spectrum sp = build(tv.volume, k, pad, storage, &r.build_ms);
  r.bytes = sp.bytes_held();
  r.storage_error = sp.storage_error();
  const SliceKernel sk = sp.slice_kernel(k);
  ImageSynthesiser synth(m);
  std::vector<double> times;
  for (const View& v : views) {
    SliceRequest rq;
    rq.basis = v.basis;
    rq.size = m;
    rq.pixel = pixel;
    Image img;
    for (int rep = 0; rep < repeats; ++rep) {
      const double t0 = thread_ms();
      img = synth.synthesise(extract_slice(sk, rq, 1));
      times.push_back(thread_ms() - t0);
    }
    r.achieved = std::max(r.achieved, nrmse(img, v.reference, v.mask));
  }
  r.ms_view = median(times);
  return r;
}

const char* family(KernelType t) {
  switch (t) {
    case KernelType::kNearest:
    case KernelType::kTrilinear:
    case KernelType::kTricubic: return "plain";
    case KernelType::kBspline: return "bspline";
    case KernelType::kKaiserBessel: return "kb";
    case KernelType::kExpSemicircle: return "es";
  }
  return "?";
}

struct GridRow {
  std::string volume;
  KernelSpec kernel;
  double pad = 0;
  SpectrumStorage storage = SpectrumStorage::kFloat32;
  MethodChoice model;
  double raw_model = 0, uniform_model = 0, bound = 0;
  Measured m;
};

double max_bound(const MethodChoice& c, const std::array<int, 3>& dims) {
  double sum = 0;
  for (int i = 0; i < 3; ++i) sum += axis_error_bound(c.kernel, double(c.padded[i]) / dims[i]);
  return sum;
}

std::vector<TestVolume> make_volumes(const std::string& data, bool quick, const std::vector<std::string>& only) {
  auto wanted = [&](const std::string& n) { return only.empty() || std::find(only.begin(), only.end(), n) != only.end(); };
  std::vector<TestVolume> out;
  struct G {
    const char* name;
    std::array<int, 3> dims;
    std::array<double, 3> spacing;
    uint32_t seed;
  };
  const G gs[] = {{"gauss_a", {96, 80, 64}, {1.0, 1.25, 1.5}, 11u}, {"gauss_b", {72, 100, 56}, {1.3, 1.0, 1.1}, 23u}};
  for (const G& g : gs) {
    if (!wanted(g.name)) continue;
    TestVolume t;
    t.name = g.name;
    t.blobs = random_gaussian_blobs(g.dims, g.spacing, 8, g.seed);
    t.volume = voxelise_gaussians(t.blobs, g.dims, g.spacing);
    out.push_back(std::move(t));
  }
  if (wanted("phantom")) out.push_back({"phantom", voxelise_phantom({128, 128, 128}), {}});
  if (quick) return out;
  const std::pair<const char*, const char*> real[] = {{"cthead", "cthead_stanford/CThead.nhdr"},
                                                      {"mr_t1", "chris_t1_mr/chris_t1.nii.gz"},
                                                      {"iguana", "iguana_ct/Iguana.nii.gz"}};
  for (const auto& [name, rel] : real) {
    if (!wanted(name)) continue;
    const std::string path = data + "/" + rel;
    if (data.empty() || !std::filesystem::exists(path)) {
      std::fprintf(stderr, "tolerance: %s not found, skipped\n", path.c_str());
      continue;
    }
    Volume v = read_volume(path);
    hounsfield_to_attenuation(v, HuMode::kAuto);
    out.push_back({name, std::move(v), {}});
  }
  return out;
}

int run(int argc, char** argv) {
  std::string csv_path, data = FWVR_DATA_DIR;
  bool quick = false;
  int repeats = 0, nviews = 0;  // 0: 2 with --quick, else 3
  std::vector<std::string> only, kernel_names_given;
  std::vector<double> pad_list, tolerance_list;
  CLI::App app{"fwvr-tolerance-bench: the tolerance rule (server/method_choice.h) against measurement.",
               "fwvr-tolerance-bench"};
  setup_app(app);
  app.add_option("--csv", csv_path, "CSV output (default: stdout)")->type_name("PATH");
  app.add_flag("--quick", quick, "Grid pads 0.2 and 1.0, 2 views, 2 repeats, no real volumes");
  app.add_option("--repeats", repeats, "Timings per view (default 3, 2 with --quick)")->check(CLI::Range(1, 100));
  app.add_option("--views", nviews, "Random directions per volume (default 3, 2 with --quick)")
      ->check(CLI::Range(1, 50));
  app.add_option("--data", data, "Folder with the real volumes")->type_name("DIR");
  app.add_option("--only", only, "Volumes to run, comma-separated")->delimiter(',')->type_name("NAME[,NAME...]");
  app.add_option("--pads", pad_list,
                 "Grid pads, comma-separated; the largest bounds the rule (memory of float at it, pads up to it)")
      ->delimiter(',')->type_name("P[,P...]")->check(kFinite)->check(CLI::Range(0.0, 4.0));
  app.add_option("--kernels", kernel_names_given, "Grid kernels, comma-separated")
      ->delimiter(',')->type_name("K[,K...]")
      ->check(checked_by([](const std::string& t) { parse_kernel(t); }, ""));
  app.add_option("--tolerances", tolerance_list, "Tolerances of the tolerance section, comma-separated")
      ->delimiter(',')->type_name("E[,E...]")->check(kFinite)->check(CLI::Range(1e-12, 0.999999));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  if (repeats == 0) repeats = quick ? 2 : 3;
  if (nviews == 0) nviews = quick ? 2 : 3;
  init_fft();

  std::FILE* csv = csv_path.empty() ? stdout : std::fopen(csv_path.c_str(), "w");
  require(csv != nullptr, csv_path + ": cannot open for writing");
  std::fprintf(csv,
               "section,volume,kernel,family,pad,storage,P,beta,predicted,raw_model,uniform_model,bound,achieved,"
               "storage_error,ms_view,ms_c2r,bytes,build_ms,tolerance,frontier,frontier_ms,cost_ratio,note\n");
  auto row = [&](const std::string& section, const std::string& vol, const MethodChoice& c, double raw, double uniform, double bound,
                 const Measured& m, double ms_c2r, double tol, const std::string& frontier, double frontier_ms,
                 const std::string& note) {
    std::fprintf(csv, "%s,%s,%s,%s,%.2f,%s,%dx%dx%d,%.3f,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4f,%.4f,%zu,%.1f,%.1e,%s,%.4f,%.3f,%s\n",
                 section.c_str(), vol.c_str(), kernel_name(c.kernel).c_str(), family(c.kernel.type), c.pad,
                 storage_name(c.storage).c_str(), c.padded[0], c.padded[1], c.padded[2], c.beta, c.predicted_error,
                 raw, uniform, bound, m.achieved, m.storage_error, m.ms_view, ms_c2r, m.bytes, m.build_ms, tol,
                 frontier.c_str(), frontier_ms, frontier_ms > 0 ? m.ms_view / frontier_ms : 0.0, note.c_str());
    std::fflush(csv);
  };

  std::vector<double> pads = quick ? std::vector<double>{0.2, 1.0} : std::vector<double>{0.2, 0.5, 1.0};
  if (!pad_list.empty()) pads = pad_list;
  const double max_pad = *std::max_element(pads.begin(), pads.end());
  std::vector<std::string> kernels = {"nearest", "linear", "cubic", "bspline", "kb4", "kb5", "kb6", "kb7",
                                      "kb8",     "es4",    "es5",   "es6",     "es7", "es8"};
  std::vector<double> tolerances = {1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6};
  if (!kernel_names_given.empty()) {
    kernels.clear();
    for (const std::string& k : kernel_names_given) kernels.push_back(kernel_name(parse_kernel(k)));
  }
  if (!tolerance_list.empty()) tolerances = tolerance_list;
  std::map<std::string, double> calibration;  // family -> max achieved / raw model
  struct CostPoint {
    std::string volume;
    int width, degree;
    double spread, ms;  // (prod P / N)^(1/3), ms per view minus the bare c2r
  };
  std::vector<CostPoint> cost_points;
  std::map<std::string, std::string> calibration_at;

  for (const TestVolume& tv : make_volumes(data, quick, only)) {
    const auto& dims = tv.volume.dims;
    const int m = default_image_size(dims, 0);
    const double pixel = fit_pixel(dims, tv.volume.spacing, m);
    std::fprintf(stderr, "tolerance: %s %d x %d x %d, M = %d, pixel %g\n", tv.name.c_str(), dims[0], dims[1], dims[2], m,
                 pixel);
    // Views and references.
    std::mt19937 rng(static_cast<uint32_t>(std::hash<std::string>{}(tv.name)));
    std::normal_distribution<double> n01(0, 1);
    std::vector<View> views(nviews);
    for (View& v : views) v.basis = make_view_basis({n01(rng), n01(rng), n01(rng)});
    double reference_error = 0;  // the reference's own predicted error (0: exact)
    if (!tv.blobs.empty()) {
      for (View& v : views) v.reference = project_gaussians(tv.blobs, v.basis, m, pixel);
    } else {
      const KernelSpec k8 = parse_kernel("kb8");
      const Spectrum ref = build(tv.volume, k8, 1.0, SpectrumStorage::kFloat32, nullptr);
      reference_error = evaluate_method(dims, k8, 1.0, SpectrumStorage::kFloat32).predicted_error;  // uniform: the larger
      ImageSynthesiser synth(m);
      for (View& v : views) v.reference = synth.synthesise(extract_slice(ref, {v.basis, m, pixel, k8}, 0));
    }
    for (View& v : views) v.mask = object_mask(v.reference);
    const double ms_c2r = bare_c2r_ms(m, 20);
    const VolumeProfile profile = volume_profile(tv.volume);

    std::vector<GridRow> grid;
    auto grid_row = [&](const std::string& name, double pad, SpectrumStorage storage) {
      GridRow g;
      g.volume = tv.name;
      g.kernel = parse_kernel(name);
      g.pad = pad;
      g.storage = storage;
      g.model = evaluate_method(dims, g.kernel, pad, storage, &profile);
      g.raw_model = interpolation_model(g.model.kernel, dims, g.model.padded, &profile);
      g.uniform_model = interpolation_model(g.model.kernel, dims, g.model.padded, nullptr);
      g.bound = max_bound(g.model, dims);
      g.m = measure(tv, views, m, pixel, g.kernel, pad, storage, repeats);
      std::string note;
      const double floor = std::max(reference_error, predicted_storage_error(SpectrumStorage::kFloat32, g.model.padded));
      const bool calibrates = storage == SpectrumStorage::kFloat32 && g.m.achieved >= 10 * floor &&
                              std::isfinite(g.raw_model) && g.raw_model > 0;
      if (calibrates) {
        const double ratio = g.m.achieved / g.raw_model;
        note = "ratio " + std::to_string(ratio);
        const std::string f = family(g.kernel.type);
        if (ratio > calibration[f]) {
          calibration[f] = ratio;
          calibration_at[f] = tv.name + " " + kernel_name(g.kernel) + " @ " + std::to_string(pad);
        }
      }
      if (storage == SpectrumStorage::kFloat32 && g.m.ms_view > ms_c2r)
        cost_points.push_back({tv.name, g.kernel.width, make_tap_polynomials(g.kernel).degree,
                               std::cbrt(double(g.model.padded[0]) / dims[0] * g.model.padded[1] / dims[1] *
                                         g.model.padded[2] / dims[2]),
                               g.m.ms_view - ms_c2r});
      row("grid", tv.name, g.model, g.raw_model, g.uniform_model, g.bound, g.m, ms_c2r, 0, "", 0, note);
      grid.push_back(g);
    };
    for (double pad : pads)
      for (const std::string& k : kernels) grid_row(k, pad, SpectrumStorage::kFloat32);
    for (const char* k : {"es4", "es6", "es8"}) grid_row(k, 0.5, SpectrumStorage::kHalf);

    // The rule for each tolerance, with room up to pad 1.0 in float.
    MethodRequest base;
    base.max_pad = max_pad;
    base.profile = profile;
    base.memory_limit = spectrum_stored_bytes(padded_dims_for(dims, max_pad), SpectrumStorage::kFloat32);
    for (double eps : tolerances) {
      MethodRequest r = base;
      r.tolerance = eps;
      const GridRow* frontier = nullptr;
      for (const GridRow& g : grid)
        if (g.m.achieved <= eps && g.model.bytes <= r.memory_limit && (!frontier || g.m.ms_view < frontier->m.ms_view))
          frontier = &g;
      const std::string fname =
          frontier ? kernel_name(frontier->kernel) + "@" + std::to_string(frontier->pad).substr(0, 4) + ":" +
                         storage_name(frontier->storage)
                   : "none";
      try {
        MethodChoice c = choose_method(dims, r);
        Measured mc = measure(tv, views, m, pixel, c.kernel, c.pad, c.storage, repeats);
        check_measured_storage(c, mc.storage_error, 0);
        // The frontier point timed again right after, side by side.
        double fms = 0;
        if (frontier)
          fms = measure(tv, views, m, pixel, frontier->kernel, frontier->pad, frontier->storage, repeats).ms_view;
        row("tolerance", tv.name, c, interpolation_model(c.kernel, dims, c.padded, &profile),
            interpolation_model(c.kernel, dims, c.padded, nullptr), max_bound(c, dims), mc, ms_c2r, eps, fname, fms,
            mc.achieved <= eps ? "met" : "MISSED");
        std::fprintf(stderr, "  eps %.0e: %s -> achieved %.2e, %.3f ms (frontier %s %.3f ms)\n", eps, describe(c).c_str(),
                     mc.achieved, mc.ms_view, fname.c_str(), fms);
      } catch (const Error& e) {
        MethodChoice none;
        std::string msg = e.what();
        for (char& ch : msg)
          if (ch == ',') ch = ';';
        row("tolerance", tv.name, none, 0, 0, 0, Measured{}, ms_c2r, eps, fname, 0, "refused: " + msg);
        std::fprintf(stderr, "  eps %.0e: refused (%s)\n", eps, e.what());
      }
    }
    // The programs' default request (default tolerance and memory limit).
    try {
      MethodRequest dr;
      dr.profile = profile;
      const MethodChoice d = choose_method(dims, dr);
      const Measured md = measure(tv, views, m, pixel, d.kernel, d.pad, d.storage, repeats);
      row("default", tv.name, d, interpolation_model(d.kernel, dims, d.padded, &profile),
          interpolation_model(d.kernel, dims, d.padded, nullptr), max_bound(d, dims), md,
          ms_c2r, kDefaultTolerance, "", 0, "");
      std::fprintf(stderr, "  default: %s -> achieved %.2e\n", describe(d).c_str(), md.achieved);
    } catch (const Error& e) {
      std::fprintf(stderr, "  default: refused (%s)\n", e.what());
    }
  }
  for (const auto& [f, ratio] : calibration) {
    std::fprintf(csv, "calibration,%s,,%s,,,,,%.4e,,,,,,,,,,,,,,%s\n", calibration_at[f].c_str(), f.c_str(), ratio,
                 calibration_at[f].c_str());
    std::fprintf(stderr, "calibration: %s c_f >= %.4f (%s)\n", f.c_str(), ratio, calibration_at[f].c_str());
  }
  // Cost model fit: ms = k_volume (W^2 + a + c (D + 1)) spread^g, least
  // squares in log with one free scale per volume (sizes differ), a, c and g
  // on a grid; the two largest residuals per volume dropped (the shared VM).
  double best_err = HUGE_VAL, best_a = 0, best_c = 0, best_g = 0;
  for (int ia = 0; ia <= 120; ++ia)
    for (int ic = 0; ic <= 40; ++ic)
    for (int ig = 0; ig <= 20; ++ig) {
      const double a = 0.5 * ia, cw = 0.1 * ic, gexp = 0.1 * ig;
      double err = 0;
      std::map<std::string, std::vector<double>> logs;
      for (const CostPoint& c : cost_points)
        logs[c.volume].push_back(std::log(
            c.ms / ((c.width * c.width + a + cw * (c.degree + 1)) * std::pow(c.spread, gexp))));
      for (auto& [v, l] : logs) {
        double mean = 0;
        for (double x : l) mean += x;
        mean /= l.size();
        std::vector<double> r2;
        for (double x : l) r2.push_back((x - mean) * (x - mean));
        std::sort(r2.begin(), r2.end());
        for (size_t i = 0; i + (r2.size() > 10 ? 2 : 0) < r2.size(); ++i) err += r2[i];
      }
      if (err < best_err) {
        best_err = err;
        best_a = a;
        best_c = cw;
        best_g = gexp;
      }
    }
  std::fprintf(csv, "cost_fit,all,,,,,,,%.4e,,,,,,,,,,,,,,a %.1f c %.2f g %.1f\n", best_err, best_a, best_c, best_g);
  std::fprintf(stderr, "cost_fit: a = %.1f, c = %.2f, g = %.1f (residual %.3f over %zu points)\n", best_a, best_c,
               best_g, best_err, cost_points.size());
  if (csv != stdout) std::fclose(csv);
  return 0;
}

}  // namespace
}  // namespace fwvr

int main(int argc, char** argv) { return fwvr::run_program("fwvr-tolerance-bench", fwvr::run, argc, argv); }
