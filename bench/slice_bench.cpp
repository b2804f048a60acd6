// fwvr-slice-bench: preprocessing and slice extraction timings as CSV on
// stdout (never run by ctest). Columns:
//   section,N,P,M,kernel,storage,threads,median_ms,ns_per_sample,ratio_c2r,ratio_r2c
// section "pre_pad", "pre_weight", "pre_fft", "pre_store": Spectrum::build
// steps for an N^3 volume, pad 0.2 (P its padded length); "bare_r2c": FFTW's
// 3-D r2c of P^3 alone; "bare_c2r": FFTW's 2-D c2r of M^2 alone; "slice":
// extract_slice of an M x M view (oblique direction), ns_per_sample over the
// (M + 1)(M/2 + 1) samples computed. ratio_c2r / ratio_r2c divide median_ms
// by the bare transforms measured in the same run: a pre_ row by the r2c
// timed between its builds, a slice row by the one-thread c2r timed between
// its runs (slice rows with one and all threads are interleaved too).
// Medians of repeats.
// Column gather (slice rows): "avx2" or "portable" (server/slice_extractor.h),
// "-" elsewhere; in_cell: the samples inside the spectrum's cell (the rest
// are zero without a gather), ns_per_cell_sample = median_ms over those.
// Section "memory" (every N, cubic builds): per storage, kernel column "-",
// median_ms column = MiB the spectrum holds, ns_per_sample column = the
// process's peak RSS in MiB during one more (untimed) build after the timed
// ones, ratio_c2r column = that peak less the RSS just before the build (the
// build's own peak: its arrays, the volume and the bench's buffers
// excluded). The peak is reset before that build (writing 5 to
// /proc/self/clear_refs) and read from VmHWM in /proc/self/status; where the
// reset is refused, getrusage's monotone peak instead (so the storages are
// built smallest first) and the ratio_c2r column 0.
// Usage: fwvr-slice-bench [repeats=7] [max_n=256: 128 skips the 256^3 rows,
// 512 adds 512^3 -> 1024^2 with a shorter list of cases] [--pre-only: the
// bare transforms and preprocessing rows, no slices]
//   [--only-n N: rows of that N only] [--slice-only: no preprocessing rows]
//   [--kernels k1,k2: slice rows of these kernels only] [--avx2-only: no
//   portable-gather rows]

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include <sys/resource.h>

#include "bench/in_cell.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "common/parallel.h"
#include "common/timing.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

namespace {

using namespace fwvr;
using Clock = std::chrono::steady_clock;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

double time_ms(const std::function<void()>& f) {
  const auto t0 = Clock::now();
  f();
  return ms_since(t0);
}

// Phantom-like smooth volume: 24 random ellipsoids with soft (Gaussian
// smoothed, ~2 voxel) edges and densities 0.1..1, inside a sphere.
Volume make_volume(int n, unsigned seed) {
  Volume v;
  v.dims = {n, n, n};
  v.name = "bench";
  v.data.assign(v.voxel_count(), 0.f);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uni(0, 1);
  struct Blob {
    double cx, cy, cz, ax, ay, az, rho;
  };
  std::vector<Blob> blobs;
  for (int b = 0; b < 24; ++b)
    blobs.push_back({(uni(rng) - 0.5) * 0.5, (uni(rng) - 0.5) * 0.5, (uni(rng) - 0.5) * 0.5, 0.05 + 0.2 * uni(rng),
                     0.05 + 0.2 * uni(rng), 0.05 + 0.2 * uni(rng), 0.1 + 0.9 * uni(rng)});
  const double edge = 2.0 / n;  // soft edge width in units of the box
  parallel_for(0, n, [&](int lo, int hi) {
    for (int k = lo; k < hi; ++k)
      for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) {
          const double x = double(i) / n - 0.5, y = double(j) / n - 0.5, z = double(k) / n - 0.5;
          double f = 0;
          for (const Blob& b : blobs) {
            const double r = std::sqrt(std::pow((x - b.cx) / b.ax, 2) + std::pow((y - b.cy) / b.ay, 2) +
                                       std::pow((z - b.cz) / b.az, 2));
            const double dist = (r - 1) * std::min({b.ax, b.ay, b.az});
            f += b.rho * 0.5 * std::erfc(dist / edge);
          }
          v.at(i, j, k) = static_cast<float>(f);
        }
  });
  return v;
}

// 2N^3 from N^3 by repeating each voxel 2 x 2 x 2: the same smooth content
// at half the cost of evaluating the ellipsoids at 512^3 (timings do not
// depend on the values).
Volume upsample2(const Volume& v) {
  Volume u;
  const int n = v.dims[0];
  u.dims = {2 * n, 2 * n, 2 * n};
  u.name = v.name;
  u.data.resize(u.voxel_count());
  parallel_for(0, 2 * n, [&](int lo, int hi) {
    for (int k = lo; k < hi; ++k)
      for (int j = 0; j < 2 * n; ++j)
        for (int i = 0; i < 2 * n; ++i) u.at(i, j, k) = v.at(i / 2, j / 2, k / 2);
  });
  return u;
}

double peak_rss_mib() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss / 1024.0;  // ru_maxrss is in KiB on Linux
}

// A "Vm...:" line of /proc/self/status in MiB, -1 when missing.
double proc_status_mib(const char* key) {
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (!f) return -1;
  char line[256];
  double mib = -1;
  const size_t n = std::strlen(key);
  while (std::fgets(line, sizeof line, f))
    if (std::strncmp(line, key, n) == 0 && line[n] == ':') {
      mib = std::atof(line + n + 1) / 1024.0;  // kB
      break;
    }
  std::fclose(f);
  return mib;
}

// Resets the process's peak RSS (VmHWM) to its current RSS; false where
// the kernel refuses it.
bool reset_peak_rss() {
  std::FILE* f = std::fopen("/proc/self/clear_refs", "w");
  if (!f) return false;
  const bool ok = std::fputs("5", f) >= 0;
  return std::fclose(f) == 0 && ok;
}

void row(const char* section, int n, int p, int m, const std::string& kernel, const std::string& storage,
         int threads, double ms, double ns_per_sample, double c2r_ms, double r2c_ms, const char* gather = "-",
         double ns_per_cell_sample = 0) {
  std::printf("%s,%d,%d,%d,%s,%s,%d,%.4f,%.3f,%.3f,%.4f,%s,%.3f\n", section, n, p, m, kernel.c_str(),
              storage.c_str(), threads, ms, ns_per_sample, c2r_ms > 0 ? ms / c2r_ms : 0.0,
              r2c_ms > 0 ? ms / r2c_ms : 0.0, gather, ns_per_cell_sample);
  std::fflush(stdout);
}

// Which slice rows to run (--only-n, --slice-only, --avx2-only, --kernels);
// empty kernels = all.
struct Filter {
  int only_n = 0;
  bool slice_only = false;
  bool avx2_only = false;
  std::vector<std::string> kernels;
  bool kernel(const char* name) const {
    return kernels.empty() || std::find(kernels.begin(), kernels.end(), name) != kernels.end();
  }
};

void run(int repeats, int max_n, bool pre_only, const Filter& filter) {
  init_fft();
  const int all = default_thread_count();
  std::printf("section,N,P,M,kernel,storage,threads,median_ms,ns_per_sample,ratio_c2r,ratio_r2c,gather,"
              "ns_per_cell_sample\n");
  Volume vol;
  for (int n : {128, 256, 512}) {
    if (n > max_n) break;
    const bool large = n == 512;
    const int M = 2 * n;
    vol = large ? upsample2(vol) : make_volume(n, 1);
    if (filter.only_n && n != filter.only_n) continue;
    SpectrumOptions base;
    base.pad = 0.2;
    base.threads = all;
    base.effort = FftEffort::kMeasure;
    // Bare transforms of the same sizes, same threads and planner effort.
    const int P = next_fast_size(static_cast<int>(std::ceil(1.2 * n - 1e-9)));
    // The rows' units are timed again between the rows' own runs (bare_r2c
    // between builds, bare_c2r between slices), and each row divides by the
    // median of its own interleaved unit: on this shared VM the speed drifts
    // by up to 2x over tens of seconds, and a unit timed once at the start
    // moved the ratios by as much (2026-12-25: cubic 5.4x-14x the c2r in
    // three runs of the same binary).
    double r2c_ms = 0, c2r_ms = 0;
    const FftPlan r2c_plan = FftPlan::r2c_3d(P, P, P, FftEffort::kMeasure, all);
    AlignedVector<float> r2c_in(size_t(P) * P * P, 0.f);
    AlignedVector<cfloat> r2c_out(size_t(P) * P * (P / 2 + 1));
    auto time_r2c = [&] { return time_ms([&] { r2c_plan.execute_r2c(r2c_in.data(), r2c_out.data()); }); };
    {
      std::vector<double> t;
      for (int r = 0; r < repeats; ++r) t.push_back(time_r2c());
      r2c_ms = median(t);
    }
    for (int threads : {1, all}) {
      const FftPlan plan = FftPlan::c2r_2d(M, M, FftEffort::kMeasure, threads);
      AlignedVector<cfloat> in(size_t(M) * (M / 2 + 1), cfloat(0, 0)), scratch(in.size());
      AlignedVector<float> out(size_t(M) * M);
      std::vector<double> t;
      for (int r = 0; r < 4 * repeats; ++r) {
        std::copy(in.begin(), in.end(), scratch.begin());  // c2r destroys its input: copy, as synthesis does
        t.push_back(time_ms([&] { plan.execute_c2r(scratch.data(), out.data()); }));
      }
      const double ms = median(t);
      if (threads == 1) c2r_ms = ms;  // the unit: one thread, as the ratios
      row("bare_c2r", n, P, M, "-", "-", threads, ms, 0, ms, r2c_ms);
    }
    row("bare_r2c", n, P, 0, "-", "-", all, r2c_ms, 0, c2r_ms, r2c_ms);
    const FftPlan c2r_plan = FftPlan::c2r_2d(M, M, FftEffort::kMeasure, 1);
    AlignedVector<cfloat> c2r_in(size_t(M) * (M / 2 + 1), cfloat(0, 0)), c2r_scratch(c2r_in.size());
    AlignedVector<float> c2r_out(size_t(M) * M);
    auto time_c2r = [&] {
      std::copy(c2r_in.begin(), c2r_in.end(), c2r_scratch.begin());
      return time_ms([&] { c2r_plan.execute_c2r(c2r_scratch.data(), c2r_out.data()); });
    };
    // Preprocessing steps (cubic: no weight; kb6: premultiplication weight).
    // Two-byte storages first, so that the peak RSS of the 512^3 rows grows
    // with the storage (see "memory").
    for (const char* kname : {"cubic", "kb6"}) {
      if (filter.slice_only) break;
      for (SpectrumStorage st : {SpectrumStorage::kHalf, SpectrumStorage::kInt16, SpectrumStorage::kFloat32}) {
        if (std::string(kname) == "kb6" && st != SpectrumStorage::kFloat32) continue;
        SpectrumOptions o = base;
        o.kernel = parse_kernel(kname);
        o.storage = st;
        std::vector<double> pad, weight, fft, store, total, unit;
        for (int r = 0; r < std::max(3, repeats / 2); ++r) {
          unit.push_back(time_r2c());
          SpectrumBuildStats s;
          (void)Spectrum::build(vol, o, &s);
          pad.push_back(s.pad_ms);
          weight.push_back(s.weight_ms);
          fft.push_back(s.fft_ms);
          store.push_back(s.store_ms);
          total.push_back(s.pad_ms + s.weight_ms + s.fft_ms + s.store_ms);
        }
        const std::string sn = storage_name(st);
        const double r2c_here = median(unit);
        row("pre_pad", n, P, 0, kname, sn, all, median(pad), 0, c2r_ms, r2c_here);
        row("pre_weight", n, P, 0, kname, sn, all, median(weight), 0, c2r_ms, r2c_here);
        row("pre_fft", n, P, 0, kname, sn, all, median(fft), 0, c2r_ms, r2c_here);
        row("pre_store", n, P, 0, kname, sn, all, median(store), 0, c2r_ms, r2c_here);
        row("pre_total", n, P, 0, kname, sn, all, median(total), 0, c2r_ms, r2c_here);
        if (std::string(kname) == "cubic") {
          // One more build, untimed, for the memory row (the peak's reset
          // kept out of the timed builds).
          const bool reset = reset_peak_rss();
          const double before_mib = proc_status_mib("VmRSS");
          const double held_mib = Spectrum::build(vol, o).bytes_held() / 1048576.0;
          const double hwm = reset ? proc_status_mib("VmHWM") : -1;
          const double peak_mib = hwm >= 0 ? hwm : peak_rss_mib();
          const double build_peak_mib = hwm >= 0 && before_mib >= 0 ? hwm - before_mib : 0;
          std::printf("memory,%d,%d,0,-,%s,%d,%.1f,%.1f,%.1f,0,-,0\n", n, P, sn.c_str(), all, held_mib, peak_mib,
                      build_peak_mib);
          std::fflush(stdout);
        }
      }
    }
    if (pre_only) continue;
    // Slice extraction per kernel; one spectrum per spatial weight.
    struct Case {
      const char* build_kernel;
      std::vector<const char*> kernels;
      SpectrumStorage storage;
    };
    const std::vector<Case> all_cases = {
        {"cubic", {"nearest", "linear", "cubic"}, SpectrumStorage::kFloat32},
        {"cubic", {"cubic"}, SpectrumStorage::kInt16},
        {"cubic", {"cubic"}, SpectrumStorage::kHalf},
        {"bspline", {"bspline"}, SpectrumStorage::kFloat32},
        {"kb4", {"kb4"}, SpectrumStorage::kFloat32},
        {"kb6", {"kb6"}, SpectrumStorage::kFloat32},
        {"kb6", {"kb6"}, SpectrumStorage::kInt16},
        {"kb6", {"kb6"}, SpectrumStorage::kHalf},
        {"kb8", {"kb8"}, SpectrumStorage::kFloat32},
        {"kb8", {"kb8"}, SpectrumStorage::kHalf},
        {"es6", {"es6"}, SpectrumStorage::kFloat32},
    };
    // 512^3: the ratios (cubic, kb6 per storage, the default es6).
    std::vector<Case> cases;
    for (const Case& c : all_cases)
      if (!large || std::string(c.build_kernel) == "cubic" || std::string(c.build_kernel) == "kb6" ||
          std::string(c.build_kernel) == "es6") {
        cases.push_back(c);
        if (large && std::string(c.build_kernel) == "cubic") cases.back().kernels = {"cubic"};
      }
    SliceRequest rq;
    rq.basis = make_view_basis({1, 0.7, 0.4});
    rq.size = M;
    rq.pixel = 1.0;
    const double samples = double(M + 1) * (M / 2 + 1);
    for (const Case& c : cases) {
      if (std::none_of(c.kernels.begin(), c.kernels.end(), [&](const char* k) { return filter.kernel(k); })) continue;
      SpectrumOptions o = base;
      o.kernel = parse_kernel(c.build_kernel);
      o.storage = c.storage;
      o.effort = FftEffort::kEstimate;  // the build is not timed here
      const Spectrum sp = Spectrum::build(vol, o);
      const double in_cell = in_cell_samples(sp.padded_dims(), rq);
      for (const char* kname : c.kernels) {
        if (!filter.kernel(kname)) continue;
        rq.kernel = parse_kernel(kname);
        for (GatherPath path : {GatherPath::kAvx2, GatherPath::kPortable}) {
          if (!gather_available(path) || (filter.avx2_only && path != GatherPath::kAvx2)) continue;
          rq.gather = path;
          const char* gname = path == GatherPath::kAvx2 ? "avx2" : "portable";
          // One thread, all threads and the c2r unit in turn, so that their
          // ratios come from the same seconds of the run.
          std::vector<int> counts = {1};
          if (path == GatherPath::kAvx2 && all > 1) counts.push_back(all);
          std::vector<std::vector<double>> t(counts.size());
          std::vector<double> unit;
          for (int threads : counts) (void)extract_slice(sp, rq, threads);  // warm the caches and pages
          for (int r = 0; r < repeats; ++r) {
            unit.push_back(time_c2r());
            for (size_t i = 0; i < counts.size(); ++i)
              t[i].push_back(time_ms([&] { (void)extract_slice(sp, rq, counts[i]); }));
          }
          for (size_t i = 0; i < counts.size(); ++i) {
            const double ms = median(t[i]);
            row("slice", n, sp.padded_dims()[0], M, kname, storage_name(c.storage), counts[i], ms,
                ms * 1e6 / samples, median(unit), r2c_ms, gname, ms * 1e6 / in_cell);
          }
        }
      }
    }
  }
}

}  // namespace

int run_bench(int argc, char** argv) {
  int repeats = 7, max_n = 256;
  bool pre_only = false;
  Filter filter;
  CLI::App app{"fwvr-slice-bench: preprocessing and slice extraction timings as CSV on stdout.", "fwvr-slice-bench"};
  fwvr::setup_app(app);
  app.add_option("repeats", repeats, "Timed runs per row (median)")->check(CLI::Range(1, 1000));
  app.add_option("max_n", max_n, "Largest volume N")->check(CLI::IsMember({128, 256, 512}));
  app.add_flag("--pre-only", pre_only, "Only the bare transforms and the preprocessing rows");
  app.add_option("--only-n", filter.only_n, "Rows of this N only")->check(CLI::IsMember({128, 256, 512}));
  app.add_flag("--slice-only", filter.slice_only, "No preprocessing rows");
  app.add_flag("--avx2-only", filter.avx2_only, "No portable-gather slice rows");
  app.add_option("--kernels", filter.kernels, "Slice rows of these kernels only (comma-separated)")->delimiter(',');
  if (const auto code = fwvr::parse_command_line(app, argc, argv)) return *code;
  run(repeats, max_n, pre_only, filter);
  return 0;
}

int main(int argc, char** argv) { return fwvr::run_program("fwvr-slice-bench", run_bench, argc, argv); }
