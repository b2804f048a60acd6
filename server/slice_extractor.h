#pragma once
// Slice extraction: samples the 3-D spectrum on the central plane of a view
// (Fourier projection-slice theorem) and returns A_0, the DFT of the M x M
// projection image, as a HalfSpectrum (common/half_spectrum.h):
//   A_0[m1, m2] = (sx sy sz / s^2) (-1)^(m1 + m2) F(kappa(m)),
//   kappa_i(m) = P_i s_i (m1 u_i + m2 v_i) / (M s),  m in [-M/2, M/2)^2,
// so that img = c2r(A_0) / M^2 is centred (pixel (M/2, M/2) on the axis) and in
// density x world length (pixel sum x s^2 = voxel sum x voxel volume).
// Only the Hermitian half m1 in [0, M/2] is computed; the Nyquist row and
// column (m = -M/2) hold the average of the samples at +M/2 and -M/2, which
// makes A_0 exactly Hermitian, so c2r equals the real part of the full
// complex inverse DFT.
//
// Implementation: the half plane (m1 in [0, M/2], m2 in [-M/2, M/2]) is cut
// into 16 x 16 tiles, handed out in spans of a few tiles of one tile row
// from two queues, the rows above and below the centre (each thread walks
// its side outwards from m2 = 0, then helps with the other side's far end;
// a thread that drew cheap units beyond the band limit takes more).
// A tile's samples touch a compact 3-D neighbourhood of the spectrum, which
// stays in cache. Per sample: kappa in double, wrapped (x into
// [-P_x/2, P_x/2), mirrored to kx >= 0, y and z into [0, P)), W tap weights
// per axis from the kernel's tap polynomials (no division, no modulo, no
// branch on the taps), then the separable W^3 sum over the ghosted rows:
// sum_z wz sum_y wy (row of W x taps), the x weights applied once at the end.
// Software pipeline: the taps of the next 16 samples are prepared and their
// rows prefetched while the current 16 are gathered. Each sample goes into
// A_0 as soon as it is gathered, sign and scale applied (no buffer of raw
// samples, no second pass over the plane, one parallel call per view); the
// Nyquist row and column, averages of two samples, are formed after the
// walk from small side arrays. The decoding map of
// int16 / half storage (server/spectrum_storage.h) is applied once per
// sample, as the sum is linear.
//
// Two gathers compute that sum: the portable one (GCC vector extensions,
// 4 floats wide, the reference) and one with AVX2 + FMA over the contiguous
// x taps (8 floats: 4 complex taps per load), F16C widening half storage and
// AVX2 widening int16, chosen at run time when the CPU has all three
// (__builtin_cpu_supports). Both share the tap preparation (positions and
// weights are bit-identical); they differ only in the order and fusion of
// the W^3 multiply-adds, so their results agree to float rounding
// (tests/server/slice_extractor_test.cpp states the bound).

#include <vector>

#include "common/geometry.h"
#include "common/half_spectrum.h"
#include "server/interpolation_kernel.h"
#include "server/spectrum.h"

namespace fwvr {

// Which gather computes the samples (see above). kAuto: AVX2 when the CPU
// supports it, else portable. Asking for kAvx2 on a CPU without it throws.
enum class GatherPath { kAuto, kPortable, kAvx2 };
bool gather_available(GatherPath path);

// Where one extraction's time went, for benchmarks (SliceRequest::profile):
// microseconds of the steady clock from the call's entry. The walk is the
// one parallel part; the rest of total_us runs on the calling thread.
struct SliceProfile {
  struct Thread {
    bool caller = false;             // the thread that called extract_slice
    double start_us = 0, end_us = 0;  // its share of the walk, wall clock
    double cpu_us = 0;               // its CPU time in that span (CLOCK_THREAD_CPUTIME_ID):
                                     // below end - start when it was descheduled
    int units = 0;                   // units of the plane it sampled
    int cpu = -1;                    // the CPU it started on (sched_getcpu)
    // With log_units: the units it took, in order: queue side (0: rows
    // m2 >= 0, 1: m2 < 0), index k in that queue (TileQueue: distance from
    // the centre row x spans + span) and the wall clock when it took the
    // unit (us from the call's entry); a unit's time is the next one's
    // start less its own (the last: end_us less its start). Lets a
    // benchmark compare the same unit's time on one thread and on each of
    // T threads.
    struct Unit {
      int side = 0, index = 0;
      double start_us = 0;
    };
    std::vector<Unit> unit_log;
  };
  double walk_begin_us = 0, walk_end_us = 0;  // before and after the parallel walk
  double total_us = 0;                        // the call, up to its return
  std::vector<Thread> threads;                // in the order they joined the walk
  bool log_units = false;                     // set by the caller: fill Thread::unit_log (a clock read per unit)
};

struct SliceRequest {
  ViewBasis basis;
  int size = 0;        // M, even
  double pixel = 0;    // s, world units, > 0
  KernelSpec kernel;   // must be supported by the spectrum
  // Band limit: samples whose index lies outside the spectrum's fundamental
  // cell (|kappa_i| > P_i / 2 in any axis) are zero, i.e. the volume is taken
  // as its band-limited (sinc) interpolant. Without it the periodic DFT
  // repeats there and aliases into the image: pixels finer than the voxels
  // (s < s_i, e.g. along z of a 1:1:2 CT at s = 1) show a ghost copy, and the
  // corners of oblique slices pick up wrapped spectrum. false keeps the
  // periodic DFT everywhere (what the direct-DFT oracle tests compare with).
  bool band_limit = true;
  GatherPath gather = GatherPath::kAuto;
  SliceProfile* profile = nullptr;  // filled when set (benchmarks); not owned
};

// Throws fwvr::Error for an unsupported kernel, odd or non-positive size,
// or a non-positive / non-finite pixel size. Checks request.kernel against
// the spectrum (Spectrum::slice_kernel) and calls the overload below.
HalfSpectrum extract_slice(const Spectrum& spectrum, const SliceRequest& request, int threads = 0);
// The same with a kernel the spectrum has already checked and resolved (a
// view plan keeps one); request.kernel is not read.
HalfSpectrum extract_slice(const SliceKernel& kernel, const SliceRequest& request, int threads = 0);

// The interpolated spectrum sum_n k(kappa - n) F[n] (separable, periodic,
// Hermitian) at one continuous index kappa = (kx, ky, kz), by the same code
// path as extract_slice (tests, direct paths). Throws like extract_slice for
// an unsupported kernel.
cfloat sample_spectrum(const Spectrum& spectrum, const KernelSpec& kernel, double kx, double ky,
                       double kz, GatherPath gather = GatherPath::kAuto);

}  // namespace fwvr
