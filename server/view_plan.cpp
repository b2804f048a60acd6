#include "server/view_plan.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdio>

#include "common/timing.h"
#include "common/wire.h"
#include "server/field_of_view.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/method_choice.h"
#include "server/slice_extractor.h"

namespace fwvr {

int finest_level_for_viewport(int image_size, int viewport_pixels) {
  if (viewport_pixels <= 0) return 1;
  int j = 1;
  // M < V 2^j, in 64 bits (V up to 2^32, j up to 31).
  while (j < 31 && static_cast<int64_t>(image_size) >= (static_cast<int64_t>(viewport_pixels) << j)) ++j;
  return j;
}

namespace {

// Predicted error of a kernel other than the one the spectrum was built for
// (one with the same spatial weight): the model on the dataset's padding and
// energy profile, plus the storage error its build measured.
double predicted_error_on(const Dataset& d, const KernelSpec& kernel) {
  const SpectrumOptions& o = d.spectrum.options();
  const MethodChoice c = evaluate_method(d.dims, d.spectrum.resolve(kernel), o.pad, o.storage, &d.profile);
  return c.interpolation_error + std::max(0.0, d.method.storage_error);
}

// plan_view's checks; every failure is an fwvr::Error (its own and those of
// the parsers and checks it calls), translated once by plan_view.
ViewPlan checked_plan(const v1::ViewRequest& request, const Dataset& dataset, int viewport_pixels,
                      const ViewLimits& limits) {
  ViewPlan plan;
  plan.request_id = request.request_id();
  plan.dataset = &dataset;
  plan.interacting = request.interacting();

  const Vec3 up = request.has_up() ? from_wire(request.up()) : Vec3{0, 0, 1};
  const bool up_zero = up.x == 0 && up.y == 0 && up.z == 0;
  plan.basis = make_view_basis(from_wire(request.direction()), up_zero ? Vec3{0, 0, 1} : up);

  // J >= 1: the stream is always a wavelet decomposition (the quantiser and
  // the client's progressive image are defined for levels 1..J).
  require(request.levels() >= 1 && request.levels() <= static_cast<uint32_t>(limits.max_levels),
          "levels " + std::to_string(request.levels()) + " outside [1, " + std::to_string(limits.max_levels) + "]");
  plan.levels = static_cast<int>(request.levels());

  plan.wavelet = request.wavelet().empty() ? kDefaultWavelet : parse_wavelet(request.wavelet());
  plan.kernel = parse_kernel(request.kernel().empty() ? dataset.kernels.front() : request.kernel());
  plan.slice_kernel = dataset.spectrum.try_slice_kernel(plan.kernel);
  require(plan.slice_kernel.has_value(), "kernel " + kernel_name(plan.kernel) + " is not available on dataset " +
                                             dataset.name + " (its spectrum was built for " +
                                             dataset.kernels.front() + ")");

  // Tolerance: the spectrum the dataset holds either meets it or the view is
  // refused with what it reaches (docs/protocol.md, ViewRequest.tolerance).
  plan.predicted_error = kernel_name(plan.kernel) == kernel_name(dataset.method.kernel)
                             ? dataset.method.predicted_error
                             : predicted_error_on(dataset, plan.kernel);
  if (request.tolerance() != 0) {
    const double eps = request.tolerance();
    require(std::isfinite(eps) && eps > 0 && eps < 1, "tolerance must be in (0, 1)");
    char text[512];
    std::snprintf(text, sizeof text,
                  "tolerance %.3g cannot be met on dataset %s: its spectrum (%s) reaches %.3g with kernel %s", eps,
                  dataset.name.c_str(), describe(dataset.method).c_str(), plan.predicted_error,
                  kernel_name(plan.kernel).c_str());
    require(plan.predicted_error <= eps, text);
  }

  if (request.size() == 0) {
    plan.size = default_image_size(dataset.dims, plan.levels);
  } else {
    require(request.size() <= static_cast<uint32_t>(limits.max_image_size) && request.size() >= 2 &&
                request.size() % 2 == 0,
            "image size " + std::to_string(request.size()) + " must be even and in [2, " +
                std::to_string(limits.max_image_size) + "]");
    plan.size = static_cast<int>(request.size());
  }
  require(plan.size <= limits.max_image_size,
          "default image size " + std::to_string(plan.size) + " of dataset " + dataset.name +
              " exceeds the server's limit of " + std::to_string(limits.max_image_size) + "; give a size");
  // levels_at_most: the deepest J the wavelet allows at M (M is a multiple
  // of 2^J for the requested J, so of 2^J' for every J' <= J).
  if (request.levels_at_most()) plan.levels = std::min(plan.levels, std::max(1, max_levels(plan.wavelet, plan.size)));
  check_levels(plan.wavelet, plan.size, plan.levels);

  if (request.fit() || request.pixel_size() == 0) {
    plan.pixel = dataset.default_pixel(plan.size);
  } else {
    const double s = request.pixel_size();
    // The field of view M s must stay within 1e-3 .. 1e3 volume extents:
    // anything else is a typo, and a tiny s puts the slice far outside the
    // spectrum's meaningful range.
    const double fov = s * plan.size;
    const double extent = volume_extent(dataset.dims, dataset.spacing);
    require(std::isfinite(s) && s > 0 && fov >= 1e-3 * extent && fov <= 1e3 * extent,
            "pixel size must be positive with a field of view within 1e-3..1e3 of the volume's extent");
    plan.pixel = s;
  }

  check_field_of_view(dataset.spectrum, plan.slice_kernel->spec(), to_volume_frame(plan.basis, dataset.direction),
                      plan.size, plan.pixel);

  const int J = plan.levels;
  const int viewport_rule = finest_level_for_viewport(plan.size, viewport_pixels);
  const int requested = request.finest_level() == 0 ? 1 : static_cast<int>(std::min<uint32_t>(request.finest_level(), 64));
  plan.finest_level = plan.interacting ? J + 1 : std::min(J + 1, std::max(viewport_rule, requested));
  plan.bands = stream_order(plan.size, J, plan.finest_level);

  // The one budget check of a view's bands: each, in frames of
  // limits.band_chunk_bytes payload bytes, must fit an empty send queue.
  if (limits.max_band_queue_bytes) {
    for (const BandSlot& b : plan.bands) {
      const size_t need = band_queue_bytes_bound(b.size, limits.band_chunk_bytes);
      require(need <= limits.max_band_queue_bytes,
              "a band of " + std::to_string(b.size) + "x" + std::to_string(b.size) +
                  (limits.band_chunk_bytes ? " in chunks of " + std::to_string(limits.band_chunk_bytes) + " bytes"
                                           : std::string()) +
                  " needs " + std::to_string(need) + " bytes of the send queue, more than its " +
                  std::to_string(limits.max_band_queue_bytes) + "; use more levels or a smaller size");
    }
  }
  return plan;
}

}  // namespace

ViewPlan plan_view(const v1::ViewRequest& request, const Dataset& dataset, int viewport_pixels,
                   const ViewLimits& limits) {
  try {
    return checked_plan(request, dataset, viewport_pixels, limits);
  } catch (const Error& e) {
    throw ProtocolError(v1::ERROR_BAD_REQUEST, e.what(), false, request.request_id());
  }
}

ViewComputation compute_view(const ViewPlan& plan, int threads) {
  using Clock = SteadyClock;
  ViewComputation out;
  SliceRequest slice;
  slice.basis = to_volume_frame(plan.basis, plan.dataset->direction);
  slice.size = plan.size;
  slice.pixel = plan.pixel;
  assert(plan.slice_kernel && "compute_view needs a plan from plan_view");
  const auto t0 = Clock::now();
  HalfSpectrum a0 = extract_slice(*plan.slice_kernel, slice, threads);
  const auto t1 = Clock::now();
  out.bands = fourier_wavelet_decompose(a0, *shared_filter_bank(plan.wavelet, plan.size), plan.levels);
  const auto t2 = Clock::now();
  out.slice_ms = ms_between(t0, t1);
  out.fwd_ms = ms_between(t1, t2);
  return out;
}

}  // namespace fwvr
