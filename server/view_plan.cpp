#include "server/view_plan.h"

#include <algorithm>
#include <cassert>
#include <chrono>
#include <cmath>

#include "common/wire.h"
#include "server/field_of_view.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/slice_extractor.h"

namespace fwvr {

int finest_level_for_viewport(int image_size, int viewport_pixels) {
  if (viewport_pixels <= 0) return 1;
  int j = 1;
  // M < V 2^j, in 64 bits (V up to 2^32, j up to 31).
  while (j < 31 && static_cast<int64_t>(image_size) >= (static_cast<int64_t>(viewport_pixels) << j)) ++j;
  return j;
}

size_t band_frame_bytes_bound(int size) {
  // Band message: payload plus at most 40 bytes of other fields and tags,
  // plus the oneof tag and length in ServerMessage and the frame prefix.
  return band_payload_bytes(size) + 64;
}

namespace {

Vec3 from_wire(const v1::Vec3& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

ViewPlan plan_view(const v1::ViewRequest& request, const Dataset& dataset, int viewport_pixels,
                   const ViewLimits& limits) {
  const uint64_t id = request.request_id();
  const auto bad = [id](const std::string& what) {
    return ProtocolError(v1::ERROR_BAD_REQUEST, what, false, id);
  };
  ViewPlan plan;
  plan.request_id = id;
  plan.dataset = &dataset;
  plan.interacting = request.interacting();

  try {
    const Vec3 up = request.has_up() ? from_wire(request.up()) : Vec3{0, 0, 1};
    const bool up_zero = up.x == 0 && up.y == 0 && up.z == 0;
    plan.basis = make_view_basis(from_wire(request.direction()), up_zero ? Vec3{0, 0, 1} : up);
  } catch (const Error& e) {
    throw bad(std::string("direction/up: ") + e.what());
  }

  // J >= 1: the stream is always a wavelet decomposition (the quantiser and
  // the client's progressive image are defined for levels 1..J).
  if (request.levels() < 1 || request.levels() > static_cast<uint32_t>(limits.max_levels)) {
    throw bad("levels " + std::to_string(request.levels()) + " outside [1, " +
              std::to_string(limits.max_levels) + "]");
  }
  plan.levels = static_cast<int>(request.levels());

  try {
    plan.wavelet = parse_wavelet(request.wavelet().empty() ? "haar" : request.wavelet());
  } catch (const Error& e) {
    throw bad(e.what());
  }
  const std::string kernel_text = request.kernel().empty() ? dataset.kernels.front() : request.kernel();
  try {
    plan.kernel = parse_kernel(kernel_text);
  } catch (const Error& e) {
    throw bad(e.what());
  }
  plan.slice_kernel = dataset.spectrum.try_slice_kernel(plan.kernel);
  if (!plan.slice_kernel) {
    throw bad("kernel " + kernel_name(plan.kernel) + " is not available on dataset " + dataset.name +
              " (its spectrum was built for " + dataset.kernels.front() + ")");
  }

  if (request.size() == 0) {
    plan.size = dataset.default_size(plan.levels);
  } else {
    if (request.size() > static_cast<uint32_t>(limits.max_image_size) || request.size() < 2 ||
        request.size() % 2 != 0) {
      throw bad("image size " + std::to_string(request.size()) + " must be even and in [2, " +
                std::to_string(limits.max_image_size) + "]");
    }
    plan.size = static_cast<int>(request.size());
  }
  if (plan.size > limits.max_image_size) {
    throw bad("default image size " + std::to_string(plan.size) + " of dataset " + dataset.name +
              " exceeds the server's limit of " + std::to_string(limits.max_image_size) + "; give a size");
  }
  try {
    check_levels(plan.wavelet, plan.size, plan.levels);
  } catch (const Error& e) {
    throw bad(e.what());
  }

  if (request.fit() || request.pixel_size() == 0) {
    plan.pixel = dataset.default_pixel(plan.size);
  } else {
    const double s = request.pixel_size();
    // The field of view M s must stay within 1e-3 .. 1e3 volume extents:
    // anything else is a typo, and a tiny s puts the slice far outside the
    // spectrum's meaningful range.
    const double fov = s * plan.size;
    if (!std::isfinite(s) || s <= 0 || fov < 1e-3 * dataset.max_extent() || fov > 1e3 * dataset.max_extent()) {
      throw bad("pixel size must be positive with a field of view within 1e-3..1e3 of the volume's extent");
    }
    plan.pixel = s;
  }

  try {
    check_field_of_view(dataset.spectrum, dataset.spectrum.resolve(plan.kernel),
                        to_volume_frame(plan.basis, dataset.direction), plan.size, plan.pixel);
  } catch (const Error& e) {
    throw bad(e.what());
  }

  const int J = plan.levels;
  const int viewport_rule = finest_level_for_viewport(plan.size, viewport_pixels);
  const int requested = request.finest_level() == 0 ? 1 : static_cast<int>(std::min<uint32_t>(request.finest_level(), 64));
  plan.finest_level = plan.interacting ? J + 1 : std::min(J + 1, std::max(viewport_rule, requested));

  plan.bands.push_back({J, BandKind::kApproximation, plan.size >> J});
  for (int j = J; j >= plan.finest_level; --j) {
    for (BandKind k : {BandKind::kDetail1, BandKind::kDetail2, BandKind::kDetail3}) {
      plan.bands.push_back({j, k, plan.size >> j});
    }
  }
  if (limits.max_band_frame_bytes) {
    for (const BandSlot& b : plan.bands) {
      if (band_frame_bytes_bound(b.size) > limits.max_band_frame_bytes) {
        throw bad("a band of " + std::to_string(b.size) + "x" + std::to_string(b.size) + " (" +
                  std::to_string(band_frame_bytes_bound(b.size)) +
                  " bytes) exceeds the session's send queue of " +
                  std::to_string(limits.max_band_frame_bytes) + " bytes; use more levels or a smaller size");
      }
    }
  }
  return plan;
}

ViewComputation compute_view(const ViewPlan& plan, int threads) {
  using Clock = std::chrono::steady_clock;
  const auto ms = [](Clock::time_point a, Clock::time_point b) {
    return std::chrono::duration<double, std::milli>(b - a).count();
  };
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
  out.slice_ms = ms(t0, t1);
  out.fwd_ms = ms(t1, t2);
  return out;
}

const HalfSpectrum& band_of(const WaveletBands& bands, const BandSlot& slot) {
  if (slot.kind == BandKind::kApproximation) return bands.approximation;
  return bands.details.at(slot.level - 1).at(static_cast<int>(slot.kind) - 1);
}

}  // namespace fwvr
