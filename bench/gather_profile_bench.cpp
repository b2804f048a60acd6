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
// --windows K (with --alternate: K such windows, one CSV line each).
// Diagnostics of the two-thread walk (2026-12-25c, docs/results/
// threads_2026-12-25c/): with --alternate, --blocked (per window the R
// one-thread views, then the R T-thread views, instead of pairs),
// --flush-mb X (the caller writes and reads X MiB before every view, so no
// view finds the previous one's samples in its CPU's caches) and
// --unit-log FILE (every view's units: thread, CPU, queue side and index,
// wall us; the same unit's time on one thread against each of T threads);
// --cpu-speed (no --alternate: per window R one-thread views on each CPU
// in turn, the calling thread moved by its affinity mask, a warm-up view
// each; the ratio of the CPUs' median ms shows a vCPU the host runs slower).
//
// --alternate columns, per window of R pairs (medians over the window's
// views unless stated; T-thread columns from the T-thread views):
//   ms_1, ms_T, ratio      median wall ms of the views, ratio = ms_1 / ms_T
//   ms_1_min, ms_T_min, ratio_min   the fastest view of each, their ratio
//                          (the best the window allowed: the host's
//                          interference only slows a view down)
//   foreign_cpu, steal     share of all CPUs' time that other processes
//                          used (/proc/stat busy less this process's) and
//                          that the hypervisor stole (/proc/stat steal,
//                          10 ms ticks), over the window's wall x CPUs
//   load1                  /proc/loadavg at the window's start
//   eff_1, eff_T           CPU time the threads spent in the walk over
//                          (threads x the view's wall): 1 when nothing is
//                          serial and no thread waits or is descheduled
//   work_T_over_1          the T threads' walk CPU over the one thread's:
//                          above 1 when the same samples cost more CPU on
//                          T threads (shared cache and memory)
//   oncpu_T                the least, over the threads, of walk CPU over
//                          walk wall: below 1 when the thread was off its
//                          CPU (another process or the host had the core)
//   prep_us, setup_us, wake_us, tail_us, finish_us
//                          from the call's entry to the parallel walk's
//                          call (checks, A_0's allocation); to the first
//                          thread's walk (the pool's job and the wake-up
//                          system call); then to the last thread's start
//                          (its wake-up); the first thread's end to the
//                          last's (imbalance); the last end to the return
//                          (the caller's wait, the Nyquist row and column)
//   unit_us_1, unit_us_caller, unit_us_workers
//                          walk CPU per unit of the plane (a span of ~4
//                          tiles) of the one-thread view, and of the calling
//                          thread and the pool workers in the T-thread view:
//                          one side slower than the other is its core (the
//                          host), both slower is sharing (cache, memory)
//   one_cpu                share of the T-thread views whose threads all
//                          started on one CPU (sched_getcpu): the
//                          scheduler had no second core for them
// so that ratio ~ T eff_T / (eff_1 work_T_over_1), and a low ratio with
// oncpu_T near 1 is ours (serial parts, wake-ups, imbalance), with oncpu_T
// or eff_1 well below 1 the machine's. At the end a summary goes to stderr:
// the median over the windows of ratio and ratio_min, all windows and those
// with oncpu_T >= 0.95, eff_1 >= 0.95 and one_cpu = 0 (none dropped).

#include <sched.h>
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
  double all_busy = 0, steal = 0, self = 0;
};
CpuTimes cpu_times() {
  CpuTimes t;
  if (std::FILE* f = std::fopen("/proc/stat", "r")) {
    unsigned long long v[8] = {};
    if (std::fscanf(f, "cpu %llu %llu %llu %llu %llu %llu %llu %llu", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5],
                    &v[6], &v[7]) == 8) {
      t.all_busy = static_cast<double>(v[0] + v[1] + v[2] + v[5] + v[6] + v[7]) / sysconf(_SC_CLK_TCK);
      t.steal = static_cast<double>(v[7]) / sysconf(_SC_CLK_TCK);
    }
    std::fclose(f);
  }
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  t.self = ru.ru_utime.tv_sec + ru.ru_stime.tv_sec + 1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
  return t;
}

double median_or_nan(const std::vector<double>& v) { return v.empty() ? std::nan("") : median(v); }

// The 1-minute load average (/proc/loadavg), or -1.
double load_average() {
  double l = -1;
  if (std::FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf", &l) != 1) l = -1;
    std::fclose(f);
  }
  return l;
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
  bool cpu_speed = false;
  app.add_flag("--cpu-speed", cpu_speed,
               "R one-thread views pinned to each CPU in turn (sched_setaffinity; a warm-up view each), per window the median wall ms "
               "on each CPU and their ratio to CPU 0");
  bool blocked = false;
  app.add_flag("--blocked", blocked,
               "With --alternate: per window the R one-thread views first, then the R T-thread views (not in pairs)");
  int flush_mb = 0;
  app.add_option("--flush-mb", flush_mb,
                 "With --alternate: before every view the calling thread writes and reads a buffer of this many MiB "
                 "(0: none), so that no view finds the one before's samples in its CPU's caches")
      ->check(CLI::Range(0, 4096));
  std::string unit_log;
  app.add_option("--unit-log", unit_log,
                 "With --alternate: CSV of every view's units (thread, side, index, wall us; SliceProfile::unit_log)");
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
  if (cpu_speed) {
    // The vCPUs' speed side by side: the same one-thread view on CPU 0, 1,
    // ... in turn (the calling thread moved by its affinity mask), so that
    // a host that runs one vCPU slower shows in one window's medians.
    const int cpus = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    std::printf("n,kernel,storage,window,reps");
    for (int c = 0; c < cpus; ++c) std::printf(",ms_cpu%d", c);
    for (int c = 1; c < cpus; ++c) std::printf(",cpu%d_over_cpu0", c);
    std::printf(",load1\n");
    for (int w = 0; w < windows; ++w) {
      const double load1 = load_average();
      std::vector<std::vector<double>> ms(static_cast<size_t>(cpus));
      // Per CPU in turn: one view to warm its caches (a view just after the
      // move runs with the other CPU's samples and is up to 1.8x slower
      // for cubic), then R timed views.
      for (int c = 0; c < cpus; ++c) {
        cpu_set_t one;
        CPU_ZERO(&one);
        CPU_SET(c, &one);
        if (sched_setaffinity(0, sizeof one, &one) != 0) return 1;
        for (int r = -1; r < reps; ++r) {
          const auto t0 = std::chrono::steady_clock::now();
          const HalfSpectrum slice = extract_slice(spectrum, rq, 1);
          if (r >= 0)
            ms[c].push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
          if (slice.count() == 0) return 1;
        }
      }
      std::printf("%d,%s,%s,%d,%d", n, kernel.c_str(), storage.c_str(), w, reps);
      for (int c = 0; c < cpus; ++c) std::printf(",%.4f", median(ms[c]));
      for (int c = 1; c < cpus; ++c) std::printf(",%.3f", median(ms[c]) / median(ms[0]));
      std::printf(",%.2f\n", load1);
      std::fflush(stdout);
    }
    return 0;
  }
  if (alternate) {
    // Windows of R pairs of views, one thread then T threads, each view with
    // its SliceProfile; per window one CSV line (columns in the header
    // comment above).
    using Clock = std::chrono::steady_clock;
    struct View {
      double wall_ms = 0;
      SliceProfile p;
    };
    std::vector<unsigned char> flush(static_cast<size_t>(flush_mb) << 20);
    unsigned flush_sum = 0;
    auto view = [&](int t) {
      if (!flush.empty()) {
        for (size_t i = 0; i < flush.size(); i += 64) flush[i] = static_cast<unsigned char>(flush[i] + 1);
        for (size_t i = 0; i < flush.size(); i += 64) flush_sum += flush[i];
      }
      View v;
      SliceRequest r = rq;
      v.p.log_units = !unit_log.empty();
      r.profile = &v.p;
      const auto t0 = Clock::now();
      const HalfSpectrum slice = extract_slice(spectrum, r, t);
      v.wall_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      if (!slice.count()) v.wall_ms = 0;
      return v;
    };
    (void)view(1);
    (void)view(threads);
    std::FILE* ulog = unit_log.empty() ? nullptr : std::fopen(unit_log.c_str(), "w");
    if (!unit_log.empty() && !ulog) {
      std::fprintf(stderr, "cannot write %s\n", unit_log.c_str());
      return 1;
    }
    if (ulog) std::fprintf(ulog, "window,rep,threads,thread,caller,cpu,seq,side,index,us\n");
    auto write_units = [&](int w, int r, int t, const SliceProfile& p) {
      if (!ulog) return;
      for (size_t i = 0; i < p.threads.size(); ++i) {
        const SliceProfile::Thread& th = p.threads[i];
        for (size_t j = 0; j < th.unit_log.size(); ++j) {
          const double end = j + 1 < th.unit_log.size() ? th.unit_log[j + 1].start_us : th.end_us;
          std::fprintf(ulog, "%d,%d,%d,%zu,%d,%d,%zu,%d,%d,%.2f\n", w, r, t, i, th.caller ? 1 : 0, th.cpu, j,
                       th.unit_log[j].side, th.unit_log[j].index, end - th.unit_log[j].start_us);
        }
      }
    };
    std::printf(
        "n,kernel,storage,threads,window,pairs,ms_1,ms_T,ratio,foreign_cpu,ms_1_min,ms_T_min,ratio_min,"
        "steal,load1,eff_1,eff_T,work_T_over_1,oncpu_T,prep_us,setup_us,wake_us,tail_us,finish_us,unit_us_1,unit_us_caller,unit_us_workers,one_cpu\n");
    std::vector<double> ratios, ratios_min, clean, clean_min;
    for (int w = 0; w < windows; ++w) {
      const CpuTimes before = cpu_times();
      const double load1 = load_average();
      const auto t0 = Clock::now();
      std::vector<View> one, many;
      if (blocked) {
        for (int r = 0; r < reps; ++r) one.push_back(view(1));
        for (int r = 0; r < reps; ++r) many.push_back(view(threads));
      } else {
        for (int r = 0; r < reps; ++r) {
          one.push_back(view(1));
          many.push_back(view(threads));
        }
      }
      for (int r = 0; r < reps; ++r) {
        write_units(w, r, 1, one[r].p);
        write_units(w, r, threads, many[r].p);
      }
      const double wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
      const CpuTimes after = cpu_times();
      const double cpus = std::max(1u, std::thread::hardware_concurrency());
      const double foreign = ((after.all_busy - before.all_busy) - (after.self - before.self)) / (wall_s * cpus);
      const double steal = (after.steal - before.steal) / (wall_s * cpus);
      int one_cpu = 0;  // T-thread views whose threads all started on one CPU
      std::vector<double> u1, uc, uw, w1, wt, eff1, efft, work, oncpu, prep, setup, wake, tail, finish;
      for (int r = 0; r < reps; ++r) {
        const SliceProfile& p1 = one[r].p;
        const SliceProfile& pt = many[r].p;
        w1.push_back(one[r].wall_ms);
        wt.push_back(many[r].wall_ms);
        const double cpu1 = p1.threads.empty() ? 0 : p1.threads[0].cpu_us;
        if (!p1.threads.empty() && p1.threads[0].units) u1.push_back(cpu1 / p1.threads[0].units);
        double caller_cpu = 0, worker_cpu = 0;
        int caller_units = 0, worker_units = 0;
        double cput = 0, first_start = 1e300, last_start = 0, first_end = 1e300, last_end = 0, least = 1e300;
        for (const SliceProfile::Thread& t : pt.threads) {
          cput += t.cpu_us;
          (t.caller ? caller_cpu : worker_cpu) += t.cpu_us;
          (t.caller ? caller_units : worker_units) += t.units;
          first_start = std::min(first_start, t.start_us);
          last_start = std::max(last_start, t.start_us);
          first_end = std::min(first_end, t.end_us);
          last_end = std::max(last_end, t.end_us);
          least = std::min(least, t.end_us > t.start_us ? t.cpu_us / (t.end_us - t.start_us) : 1.0);
        }
        eff1.push_back(cpu1 / p1.total_us);
        efft.push_back(cput / (static_cast<double>(pt.threads.size()) * pt.total_us));
        work.push_back(cput / cpu1);
        oncpu.push_back(least);
        bool same = pt.threads.size() > 1;
        for (const SliceProfile::Thread& t : pt.threads) same = same && t.cpu == pt.threads[0].cpu;
        one_cpu += same;
        if (caller_units) uc.push_back(caller_cpu / caller_units);
        if (worker_units) uw.push_back(worker_cpu / worker_units);
        prep.push_back(pt.walk_begin_us);
        setup.push_back(first_start);
        wake.push_back(last_start - first_start);
        tail.push_back(last_end - first_end);
        finish.push_back(pt.total_us - last_end);
      }
      const double m1 = median(w1), mt = median(wt);
      const double n1 = *std::min_element(w1.begin(), w1.end()), nt = *std::min_element(wt.begin(), wt.end());
      std::printf("%d,%s,%s,%d,%d,%d,%.4f,%.4f,%.3f,%.3f,%.4f,%.4f,%.3f,%.3f,%.2f,%.3f,%.3f,%.3f,%.3f,%.1f,%.1f,%.1f,%.1f,%.1f,%.2f,%.2f,%.2f,%.3f\n",
                  n, kernel.c_str(), storage.c_str(), threads, w, reps, m1, mt, m1 / mt, foreign, n1, nt, n1 / nt, steal,
                  load1, median(eff1), median(efft), median(work), median(oncpu), median(prep), median(setup), median(wake),
                  median(tail), median(finish), median_or_nan(u1), median_or_nan(uc), median_or_nan(uw), static_cast<double>(one_cpu) / reps);
      std::fflush(stdout);
      ratios.push_back(m1 / mt);
      ratios_min.push_back(n1 / nt);
      if (median(oncpu) >= 0.95 && median(eff1) >= 0.95 && one_cpu == 0) {
        clean.push_back(m1 / mt);
        clean_min.push_back(n1 / nt);
      }
    }
    if (ulog) std::fclose(ulog);
    if (flush_sum == 1) std::fprintf(stderr, " ");  // keeps the flush loops
    std::fprintf(stderr, "%s %s n=%d T=%d: median over %d windows: ratio %.3f, ratio_min %.3f", kernel.c_str(),
                 storage.c_str(), n, threads, windows, median(ratios), median(ratios_min));
    if (!clean.empty())
      std::fprintf(stderr, "; over the %zu with oncpu_T, eff_1 >= 0.95 and one_cpu 0: ratio %.3f, ratio_min %.3f",
                   clean.size(), median(clean), median(clean_min));
    std::fprintf(stderr, "\n");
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
