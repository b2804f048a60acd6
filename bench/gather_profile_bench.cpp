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
// not the view's).

#include <time.h>

#include <cmath>
#include <cstdio>
#include <string>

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
