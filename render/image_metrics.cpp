#include "render/image_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "common/error.h"

namespace fwvr {

ImageErrors compare_images(const Image& a, const Image& reference, std::span<const std::uint8_t> mask) {
  require(a.width == reference.width && a.height == reference.height,
          "compare_images: image is " + std::to_string(a.width) + "x" + std::to_string(a.height) +
              ", reference is " + std::to_string(reference.width) + "x" + std::to_string(reference.height));
  const std::size_t n = reference.pixels.size();
  require(a.pixels.size() == n && n == static_cast<std::size_t>(a.width) * static_cast<std::size_t>(a.height),
          "compare_images: pixel count does not match the image size");
  require(mask.empty() || mask.size() == n,
          "compare_images: mask has " + std::to_string(mask.size()) + " entries, expected " + std::to_string(n));

  ImageErrors r;
  double sum_sq = 0, lo = std::numeric_limits<double>::infinity(), hi = -lo;
  bool nan = false;
  for (std::size_t i = 0; i < n; ++i) {
    if (!mask.empty() && mask[i] == 0) continue;
    const double ref = reference.pixels[i];
    const double e = static_cast<double>(a.pixels[i]) - ref;
    nan = nan || std::isnan(e);
    sum_sq += e * e;
    r.max_abs = std::max(r.max_abs, std::abs(e));
    lo = std::min(lo, ref);
    hi = std::max(hi, ref);
    ++r.count;
  }
  require(r.count > 0, "compare_images: no pixels selected");
  const double kNaN = std::numeric_limits<double>::quiet_NaN();
  const double kInf = std::numeric_limits<double>::infinity();
  if (nan) return {r.count, kNaN, kNaN, kNaN, kNaN, kNaN};  // std::max drops NaN; say it explicitly
  r.rms = std::sqrt(sum_sq / static_cast<double>(r.count));
  r.range = hi - lo;
  if (r.rms == 0) {
    r.nrmse = 0;
    r.psnr_db = kInf;
  } else if (r.range == 0) {
    r.nrmse = kInf;
    r.psnr_db = -kInf;
  } else {
    r.nrmse = r.rms / r.range;
    r.psnr_db = 20.0 * std::log10(r.range / r.rms);
  }
  return r;
}

double nrmse(const Image& a, const Image& reference, std::span<const std::uint8_t> mask) {
  return compare_images(a, reference, mask).nrmse;
}
double psnr(const Image& a, const Image& reference, std::span<const std::uint8_t> mask) {
  return compare_images(a, reference, mask).psnr_db;
}
double max_abs_error(const Image& a, const Image& reference, std::span<const std::uint8_t> mask) {
  return compare_images(a, reference, mask).max_abs;
}

std::vector<std::uint8_t> object_mask(const Image& reference, double fraction) {
  float mx = 0;
  for (float v : reference.pixels) mx = std::max(mx, v);
  const float threshold = static_cast<float>(fraction) * mx;
  std::vector<std::uint8_t> mask(reference.pixels.size());
  for (size_t i = 0; i < mask.size(); ++i) mask[i] = reference.pixels[i] > threshold;
  return mask;
}

}  // namespace fwvr
