#pragma once
// Method choice from a tolerance (issue #14; docs/method.md, section 6): from
// an accuracy eps, the padding allowed (or fixed) and a memory limit, the
// kernel (family, width, hence beta), the padding and the storage of the
// spectrum, the cheapest per view whose predicted error is at most eps.
//
// Error model (the quantity: NRMSE of the rendered image, rms / range of the
// reference, the interpolation error the study charts against the DTFT).
// Interpolating the DFT of the weighted volume g = w f with kernel k at an
// off-grid index multiplies every replica j of the periodic volume by
// w(t) khat(t + j), t = x / P (server/interpolation_kernel.h), so along one
// axis the relative error of a voxel at t is at most
//   E(t) = |w(t) khat(t) - 1| + sum_{j != 0} |w(t) khat(t + j)|,
// dishing (the first term: zero for premultiplied kernels) plus the replicas'
// weights (aliasing), evaluated from the kernel's own khat and weight (no
// table), |j| <= 3. The object lies in |t| <= N_i / (2 P_i) = 1 / (2 sigma_i),
// so max_t E(t) bounds the relative error of axis i (axis_error_bound:
// FINUFFT's aliasing estimate made exact for fwvr's kernels; for ES it falls
// like exp(-pi W sqrt(1 - 1/sigma)), docs/method.md compares the two). E
// peaks at the box's edge, where objects rarely have mass, so the bound is
// 8-300x above the measured errors. The model weights E^2 by where the
// volume's energy is instead (axis_error_model):
//   e_i = sqrt( sum_n m_i[n] E((n - N_i/2) / P_i)^2 / sum_n m_i[n] ),
//   m_i[n] = sum of f^2 over the voxels with index n on axis i
// (volume_profile; without a profile, m_i uniform: an object that fills its
// box). The separable 3-D weight is prod_i (1 + E_i) - 1 <= sum_i E_i to
// first order, so the axes add (x3 for a cube; dishing is coherent across
// axes), and
//   predicted interpolation error = c_f sum_i e_i,
// with one constant c_f per family (nearest/linear/cubic, bspline, KB, ES)
// calibrated from measurements fwvr-tolerance-bench reproduces (its
// "calibration" rows: the largest measured / model ratio over the phantom,
// the Gaussian volumes and the real volumes, rounded up; docs/results.md).
// A projection averages E along the ray and the NRMSE divides by the range,
// not the rms, so c_f < 1.
//
// Storage error: float's FFT rounding is the floor (2^-24 sqrt(log2 P^3),
// 2.9e-7 at 256^3); two-byte storage adds its encoding error, predicted before
// the build for half as fp16's rounding (2.07e-4 rms relative, see
// predicted_storage_error), and measured by the build
// (Spectrum::storage_error: relative rms over the whole spectrum, which by
// Parseval is the relative rms over the padded volume; a projection gets
// less of it, so it is an upper estimate). Two-byte storage is used only
// where that error is at most eps / 3; int16's error depends on the
// spectrum's dynamic range (it is not known before the FFT), so the rule
// never picks it, and when asked for (--storage int16) its measured error is
// checked after the build (check_measured_storage).
//
// Cost model (per view): the slice extractor's gather (server/slice_extractor.h)
// sums W^3 taps per slice sample, but as W^2 rows of W contiguous x taps,
// one or two vector loads each (4 complex floats per AVX2 load), so the
// measured time per view grows like W^2, not W^3, plus a fixed part per
// sample (coordinates, the kernel's finish, the store) and the tap weights:
// one vector Horner step per degree and axis for all W <= 8 taps at once
// (degree D = W + 4 for KB / ES, 3 for cubic and bspline), so D + 1 steps,
// not W (D + 1) multiply-adds; and a little with the padding:
//   cost = (W^2 + a + c (D + 1)) (prod_i P_i / N_i)^(g / 3),
// a = 16, c = 1.5, g = 0.4: the least-squares fit of log time less the bare c2r
// over the grid rows (the bench's "cost_fit" line). Only the order matters.
//
// Rule: over the candidates (every kernel family and width, premultiplied
// as fwvr's defaults are: nearest, linear, cubic and bspline plain, KB and
// ES premultiplied; pads kPadCandidates up to max_pad, or the fixed pad;
// float, and half where its predicted error is <= eps / 3), keep those with
//   predicted interpolation + storage error <= eps (both added),
//   stored bytes <= the memory limit,
//   sigma_i >= 1/2 + 1/sqrt(2) on every axis for a kernel that does not
//   suppress replicas (server/field_of_view.h): then no view that fits the
//   volume reaches the first copy, at (sigma - 1/2) N, as the picture reaches
//   at most N / sqrt(2) from the centre;
// and take the least cost, then the least memory, then ES before KB (equal
// cost: ES is the family the default was measured with, issue #10), then the
// lower predicted error. None left: fwvr::Error with the best reachable eps
// (the lowest predicted error of the candidates within the memory limit)
// and the method that reaches it.

#include <array>
#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "server/interpolation_kernel.h"
#include "server/spectrum.h"
#include "server/spectrum_storage.h"
#include "server/volume.h"

namespace fwvr {

// The programs' tolerance when none is given: at 20 % padding it selects the
// default method of issue #10, es6 (peak ghost < 1e-3 of the object's
// maximum, docs/results.md); es5 predicts above it.
inline constexpr double kDefaultTolerance = 1e-4;
// Pads the rule tries when none is fixed (then up to max_pad).
inline constexpr double kPadCandidates[] = {0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.75, 1.0};

// Where a volume's energy lies along each grid axis: energy[i][n] = sum of
// f^2 over the voxels whose index on axis i is n (N_i values).
struct VolumeProfile {
  std::array<std::vector<double>, 3> energy;
};
VolumeProfile volume_profile(const Volume& volume);

// max_t E(t) over |t| <= 1/(2 axis_sigma), the kernel's own oversampling
// (its beta; 0 = 2) as given; +inf where premultiplication is undefined.
double axis_error_bound(const KernelSpec& kernel, double axis_sigma);
// e_i of one axis of N voxels padded to P, weighted by `energy` (N values;
// null or empty: uniform).
double axis_error_model(const KernelSpec& kernel, int n, int p, const std::vector<double>* energy = nullptr);
// c_f above.
double family_constant(KernelType type);
// sum_i e_i for a volume of dims N padded to P, the kernel tuned to
// min_i P_i / N_i as Spectrum::build tunes it; and c_f times it.
double interpolation_model(const KernelSpec& kernel, const std::array<int, 3>& dims,
                           const std::array<int, 3>& padded, const VolumeProfile* profile = nullptr);
double predicted_interpolation_error(const KernelSpec& kernel, const std::array<int, 3>& dims,
                                     const std::array<int, 3>& padded, const VolumeProfile* profile = nullptr);
// Before the build, for a spectrum of padded dims P: float32's FFT rounding,
// 2^-24 sqrt(log2(Px Py Pz)) (rms relative error of a float FFT); half adds
// fp16's rounding 2^-11 / sqrt(8 ln 2) = 2.07e-4 (round to nearest with a 10-bit
// mantissa, values spread evenly in log); -1 (unknown) for int16.
double predicted_storage_error(SpectrumStorage storage, const std::array<int, 3>& padded);
// (W^2 + a + c (D + 1)) (prod P_i / N_i)^(g/3).
double view_cost(const KernelSpec& kernel, const std::array<int, 3>& dims, const std::array<int, 3>& padded);

struct MethodRequest {
  double tolerance = kDefaultTolerance;  // eps, relative NRMSE, in (0, 1)
  // Fixed padding (--pad); < 0: the rule picks from kPadCandidates <= max_pad.
  double pad = -1;
  double max_pad = 1.0;
  // Bytes the stored spectrum may hold (spectrum_stored_bytes). 0: with a
  // chosen pad, what float storage at the default pad 0.2 holds (the
  // programs' memory before the rule); with a fixed pad, no limit here
  // (Spectrum::build still checks physical memory).
  size_t memory_limit = 0;
  std::optional<KernelSpec> kernel;        // fixed kernel (--interp)
  std::optional<SpectrumStorage> storage;  // fixed storage (--storage)
  std::optional<VolumeProfile> profile;    // the volume's (volume_profile); none: uniform
};

struct MethodChoice {
  KernelSpec kernel;                 // oversampling resolved (min_i P_i / N_i)
  double pad = 0;
  SpectrumStorage storage = SpectrumStorage::kFloat32;
  std::array<int, 3> padded{0, 0, 0};
  double beta = 0;                   // KB / ES shape (0 for the others)
  double interpolation_error = 0;    // predicted, c_f sum_i e_i
  double storage_error = 0;          // predicted (or measured, after check_measured_storage); -1 unknown
  double predicted_error = 0;        // the sum of both (interpolation alone when storage is unknown)
  double cost = 0;                   // view_cost
  size_t bytes = 0;                  // spectrum_stored_bytes
  bool meets = false;                // predicted_error <= the request's tolerance (and the checks above)
};

// One line for logs and the renderer: "es6 (beta 11.4) @ pad 0.20 float,
// padded 160 x 160 x 160, predicted error 6.6e-05, cost 49.4, 17.8 MiB".
std::string describe(const MethodChoice& choice);

// One method evaluated for a volume (no rule): its predicted errors, cost, bytes.
MethodChoice evaluate_method(const std::array<int, 3>& dims, const KernelSpec& kernel, double pad,
                             SpectrumStorage storage, const VolumeProfile* profile = nullptr);

// Every candidate of the rule for `request` (fixed kernel, pad or storage
// narrow the set), each with `meets` set; sorted by the rule's order.
std::vector<MethodChoice> method_candidates(const std::array<int, 3>& dims, const MethodRequest& request);

// The rule. Throws fwvr::Error for a tolerance outside (0, 1) or a bad pad,
// and, when no candidate meets eps, with the best reachable eps and its
// method in the message.
MethodChoice choose_method(const std::array<int, 3>& dims, const MethodRequest& request);

// After the build: the storage error measured by the spectrum
// (Spectrum::storage_error) replaces the prediction. Throws fwvr::Error when
// it is above tolerance / 3 (two-byte storage only; tolerance <= 0 skips the
// check).
void check_measured_storage(MethodChoice& choice, double measured_storage_error, double tolerance);

// What the programs take from their flags (fwvr-render, fwvr-server):
// --tolerance, --max-pad, --memory-limit, and which of --interp (--kernel),
// --pad and --storage were given, which then fix their part of the choice.
struct MethodOptions {
  double tolerance = 0;  // eps; 0: no rule, the spectrum options' method as given (still evaluated)
  double max_pad = 1.0;
  size_t memory_limit = 0;  // MethodRequest::memory_limit
  bool kernel_fixed = false, pad_fixed = false, storage_fixed = false;
};

// The method for `volume`: with a tolerance, the rule (its profile from the
// volume; the fixed parts from `spectrum`), else `spectrum`'s own method
// evaluated; `spectrum`'s kernel, pad and storage are set to it. Throws
// fwvr::Error as choose_method.
MethodChoice resolve_method(const Volume& volume, const MethodOptions& options, SpectrumOptions& spectrum);

}  // namespace fwvr
