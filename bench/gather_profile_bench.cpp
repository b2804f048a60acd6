// fwvr-gather-profile-bench: one spectrum build and one slice extraction of
// fwvr-slice-bench's geometry (N^3 volume at pad 0.2, M = 2N view, pixel 1,
// direction (1, 0.7, 0.4), one thread), for a cache simulator rather than a
// clock: the shared VM has no hardware counters, so the cache misses of the
// gather come from
//   valgrind --tool=callgrind --cache-sim=yes --D1=49152,12,64
//     --LL=1048576,16,64 --toggle-collect='*tiles_*'
//     build/bench/fwvr-gather-profile-bench --n 512
// (the toggle counts only the gather's tile walk, not the build). Prints the
// view's size, the samples inside the spectrum's cell and the extraction's
// thread CPU ms (meaningless under valgrind; a check that it ran).
// Options: --n N (256), --kernel K (cubic), --storage S (float), --reps R (1),
// --threads T (1; with T > 1 the printed ms is the calling thread's CPU time,
// not the view's), --alternate (a clock rather than a simulator: R pairs of
// views on one thread and on T threads, one after the other, then the
// median wall ms of each and their ratio; warm caches, as fwvr-slice-bench),
// --windows K (with --alternate: K such windows, each with the share of
// the CPUs that other processes used meanwhile).

#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "bench/in_cell.h"
#include "common/cli.h"
#include "common/geometry.h"
#include "server/interpolation_kernel.h"
#include "server/phantom.h"
#include "server/slice_extractor.h"
#include "server/spectrum_storage.h"
#include "server/spectrum.h"

namespace fwvr {
namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

// Seconds of CPU time: all CPUs' non-idle time (/proc/stat, USER_HZ ticks)
// and this process's (getrusage).
struct CpuTimes {
  double all_busy = 0, self = 0;
};
CpuTimes cpu_times() {
  CpuTimes t;
  if (std::FILE* f = std::fopen("/proc/stat", "r")) {
    unsigned long long v[8] = {};
    if (std::fscanf(f, "cpu %llu %llu %llu %llu %llu %llu %llu %llu", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5],
                    &v[6], &v[7]) == 8)
      t.all_busy = static_cast<double>(v[0] + v[1] + v[2] + v[5] + v[6] + v[7]) / sysconf(_SC_CLK_TCK);
    std::fclose(f);
  }
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  t.self = ru.ru_utime.tv_sec + ru.ru_stime.tv_sec + 1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
  return t;
}

double cpu_ms() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}

int run(int argc, char** argv) {
  int n = 256, reps = 1, threads = 1;
  std::string kernel = "cubic", storage = "float";
  CLI::App app{"fwvr-gather-profile-bench: one build and slice of fwvr-slice-bench's geometry, for a cache simulator.",
               "fwvr-gather-profile-bench"};
  setup_app(app);
  app.add_option("--n", n, "Volume N (N^3 phantom, view M = 2N)")->check(CLI::Range(16, 1024));
  app.add_option("--kernel", kernel, "Interpolation kernel");
  app.add_option("--storage", storage, "Spectrum storage: float, int16, half");
  app.add_option("--reps", reps, "Extractions")->check(CLI::Range(1, 1000));
  app.add_option("--threads", threads, "Threads of the extraction (the build uses all)")->check(CLI::Range(1, 256));
  bool alternate = false;
  int windows = 1;
  app.add_flag("--alternate", alternate, "Time R pairs of views on 1 and on T threads (wall clock)");
  app.add_option("--windows", windows, "With --alternate: windows of R pairs, one line each")->check(CLI::Range(1, 10000));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;

  const Volume volume = voxelise_phantom(head_phantom(), {n, n, n});
  SpectrumOptions o;
  o.pad = 0.2;
  o.kernel = parse_kernel(kernel);
  o.storage = parse_storage(storage);
  o.effort = FftEffort::kEstimate;
  const Spectrum spectrum = Spectrum::build(volume, o);

  SliceRequest rq;
  rq.basis = make_view_basis({1, 0.7, 0.4});
  rq.size = 2 * n;
  rq.pixel = 1.0;
  rq.kernel = o.kernel;
  const auto& P = spectrum.padded_dims();
  const double in_cell = in_cell_samples(P, rq);
  if (alternate) {
    // Windows of R pairs; per window the medians, their ratio and the CPU
    // time others used meanwhile (all CPUs' busy time from /proc/stat less
    // this process's, over wall x CPUs): on the shared VM a window with
    // another process on a core says nothing about two threads.
    using Clock = std::chrono::steady_clock;
    auto wall_ms = [&](int t) {
      const auto t0 = Clock::now();
      const HalfSpectrum slice = extract_slice(spectrum, rq, t);
      const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      return slice.count() ? ms : 0.0;
    };
    (void)wall_ms(1);
    (void)wall_ms(threads);
    std::printf("n,kernel,storage,threads,window,pairs,ms_1,ms_T,ratio,foreign_cpu\n");
    for (int w = 0; w < windows; ++w) {
      const CpuTimes before = cpu_times();
      const auto t0 = Clock::now();
      std::vector<double> one, many;
      for (int r = 0; r < reps; ++r) {
        one.push_back(wall_ms(1));
        many.push_back(wall_ms(threads));
      }
      const double wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
      const CpuTimes after = cpu_times();
      const double foreign = ((after.all_busy - before.all_busy) - (after.self - before.self)) /
                             (wall_s * std::max(1u, std::thread::hardware_concurrency()));
      const double m1 = median(one), mt = median(many);
      std::printf("%d,%s,%s,%d,%d,%d,%.4f,%.4f,%.3f,%.3f\n", n, kernel.c_str(), storage.c_str(), threads, w, reps,
                  m1, mt, m1 / mt, foreign);
      std::fflush(stdout);
    }
    return 0;
  }
  double best = 1e300;
  for (int r = 0; r < reps; ++r) {
    const double t0 = cpu_ms();
    const HalfSpectrum slice = extract_slice(spectrum, rq, threads);
    best = std::min(best, cpu_ms() - t0);
    if (slice.count() == 0) return 1;
  }
  std::printf("n,P,M,kernel,storage,in_cell_samples,extract_cpu_ms\n%d,%d,%d,%s,%s,%.0f,%.3f\n", n, P[0], rq.size,
              kernel.c_str(), storage.c_str(), in_cell, best);
  return 0;
}

}  // namespace
}  // namespace fwvr

int main(int argc, char** argv) { return fwvr::run_program("fwvr-gather-profile-bench", fwvr::run, argc, argv); }
