// fwvr-coder-profile-bench: the band encoder and decoder alone, on the
// analytic head-phantom view of the coded-stream tests
// (tests/support/coded_view_support.h), repeated, for a profiler:
//   valgrind --tool=callgrind build/bench/fwvr-coder-profile-bench --reps 3
// (callgrind counts instructions, which stay repeatable on a loaded machine;
// perf has no counters on the shared VM). Prints per wavelet the stream's
// bytes, its FNV-1a hash (to check that a change of the coder's code keeps
// the bytes), the thread CPU ms of the best encode and decode, and the step
// count. Options: --size M (256), --levels J (3), --reps N (5), --adaptive
// (no lazy refinement), --spatial-levels K (2), --wavelet NAME (all three),
// --code-bytes N (0: the whole stream; N: the prefix a budgeted request
// codes, CodingOptions::code_bytes; the decode then runs the steps it holds).

#include <time.h>

#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include "client/band_decoder.h"
#include "common/cli.h"
#include "common/error.h"
#include "server/band_encoder.h"
#include "tests/support/coded_view_support.h"

namespace {

using namespace fwvr;

double cpu_ms() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}

uint64_t fnv1a(const std::vector<uint8_t>& bytes) {
  uint64_t h = 1469598103934665603ull;
  for (uint8_t b : bytes) h = (h ^ b) * 1099511628211ull;
  return h;
}

int run(int argc, char** argv) {
  int M = 256, J = 3, reps = 5, spatial = 2;
  uint64_t code_bytes = 0;
  bool adaptive = false, no_zero_block = false, no_packed = false, two_estimators = false;
  std::string only;
  CLI::App app{"fwvr-coder-profile-bench: the band encoder and decoder alone, for a profiler.",
               "fwvr-coder-profile-bench"};
  setup_app(app);
  app.add_option("--size", M, "Image size M")->check(CLI::Range(16, 2048));
  app.add_option("--levels", J, "Levels J (at most what the wavelet allows)")->check(CLI::Range(1, 8));
  app.add_option("--reps", reps, "Repetitions")->check(CLI::Range(1, 1000));
  app.add_option("--wavelet", only, "haar, spline2 or cdf97 (default: all)");
  app.add_flag("--adaptive", adaptive, "Adaptive refinement bits instead of lazy ones");
  app.add_flag("--no-zero-block", no_zero_block, "The cleanup pass without zero-block symbols (CodingOptions::zero_block)");
  app.add_flag("--no-packed", no_packed, "Later refinement bits one at a time (CodingOptions::packed_refinement)");
  app.add_flag("--two-estimators", two_estimators, "Two mixed estimators per context (CodingOptions::one_estimator off)");
  app.add_option("--spatial-levels", spatial, "Spatial DWT levels of A_J (CodingOptions::spatial_levels)")
      ->check(CLI::Range(0, coding::kMaxSpatialLevels));
  app.add_option("--code-bytes", code_bytes, "Prefix coding: CodingOptions::code_bytes (0: whole stream)");
  if (const auto code = parse_command_line(app, argc, argv)) return *code;

  std::printf("wavelet,size,levels,lazy,spatial_levels,stream_bytes,hash,steps,encode_ms,decode_ms\n");
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    if (!only.empty() && wavelet_name(w) != only) continue;
    const int levels = std::min(J, max_levels(w, M));
    const auto view = testing::coded_test_view(M, w, levels);
    const FilterBank& bank = *shared_filter_bank(w, M);
    CodingOptions o;
    o.lazy_refinement = !adaptive;
    o.spatial_levels = spatial;
    o.zero_block = !no_zero_block;
    o.packed_refinement = !no_packed;
    o.one_estimator = !two_estimators;
    o.code_bytes = code_bytes;
    EncodedView e;
    double encode_ms = 1e300, decode_ms = 1e300;
    for (int r = 0; r < reps; ++r) {
      const double t0 = cpu_ms();
      e = encode_view(view.bands, bank, o);
      encode_ms = std::min(encode_ms, cpu_ms() - t0);
    }
    for (int r = 0; r < reps; ++r) {
      const double t0 = cpu_ms();
      BandDecoder d(e.layout);
      d.feed(0, e.stream, e.complete ? e.layout.total_steps() : e.packets.empty() ? 0 : e.packets.back().steps);
      decode_ms = std::min(decode_ms, cpu_ms() - t0);
    }
    std::printf("%s,%d,%d,%d,%d,%zu,%016llx,%llu,%.3f,%.3f\n", wavelet_name(w).c_str(), M, levels, adaptive ? 0 : 1,
                e.layout.spatial_levels, e.stream.size(), static_cast<unsigned long long>(fnv1a(e.stream)),
                static_cast<unsigned long long>(e.layout.total_steps()), encode_ms, decode_ms);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-coder-profile-bench", run, argc, argv); }
