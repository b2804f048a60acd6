#include "server/field_of_view.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "common/error.h"

namespace fwvr {

double fit_pixel(const std::array<int, 3>& dims, const std::array<double, 3>& spacing, int size) {
  return volume_extent(dims, spacing) / size;
}

bool suppresses_replicas(const KernelSpec& kernel, double sigma) {
  const bool gridding = kernel.type == KernelType::kKaiserBessel || kernel.type == KernelType::kExpSemicircle;
  // 1.2 less the rounding of P = next fast size >= ceil(1.2 N), which only rounds up.
  return gridding && kernel.premultiply && kernel.width >= 6 && sigma >= 1.2 - 1e-9;
}

double Period::oversampling() const {
  double sigma = 1e300;
  for (int a = 0; a < 3; ++a) sigma = std::min(sigma, double(padded[a]) / dims[a]);
  return sigma;
}

Period period_of(const Spectrum& spectrum) {
  return {spectrum.volume_dims(), spectrum.padded_dims(), spectrum.spacing(), spectrum.options().pad};
}

Period planned_period(const std::array<int, 3>& dims, const std::array<double, 3>& spacing, double pad) {
  return {dims, padded_dims_for(dims, pad), spacing, pad};
}

void check_field_of_view(const Period& period, const KernelSpec& kernel, const ViewBasis& b, int size,
                         double pixel) {
  if (suppresses_replicas(kernel, period.oversampling())) return;
  const auto& n = period.dims;
  const auto& p = period.padded;
  const auto& s = period.spacing;
  const double fov = size * pixel;
  for (int i = 0; i < 3; ++i) {
    const double reach = 0.5 * fov * (std::abs(b.u[i]) + std::abs(b.v[i]));
    const double first_copy = (p[i] - 0.5 * n[i]) * s[i];
    if (reach > first_copy) {
      char text[512];
      std::snprintf(text, sizeof text,
                    "the field of view (%d px x %g = %g world units) reaches the first copy of the padded "
                    "volume along grid axis %c (period %g, copy from %g off centre) and kernel %s does not "
                    "suppress copies: use --fit or a smaller --size/--pixel, a larger --pad (now %.2f), or "
                    "kernel es6 / kb6",
                    size, pixel, fov, "xyz"[i], p[i] * s[i], first_copy, kernel_name(kernel).c_str(),
                    period.pad);
      throw Error(text);
    }
  }
}

}  // namespace fwvr
