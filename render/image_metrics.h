#pragma once
// Error measures between a rendered image and a reference, used by every
// accuracy test and chart. With e = a - ref over the compared pixels P
// (all pixels, or those where the mask is non-zero), |P| = n:
//   rms     = sqrt(sum_P e^2 / n)
//   range   = max_P ref - min_P ref          (the reference's dynamic range)
//   nrmse   = rms / range                    (dimensionless; 0.01 = 1 %)
//   psnr_db = 20 log10(range / rms)          (peak = range, not max(ref))
//   max_abs = max_P |e|
// Sums run in double. Edge cases: rms = 0 gives nrmse 0 and psnr +inf; range
// = 0 with rms > 0 gives nrmse +inf and psnr -inf. A NaN in either image
// makes the results NaN (it is not skipped: a NaN in a render is an error).

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "common/image.h"

namespace fwvr {

struct ImageErrors {
  std::size_t count = 0;  // compared pixels
  double rms = 0;         // root mean square of a - ref (image units)
  double max_abs = 0;     // largest |a - ref| (image units)
  double range = 0;       // max(ref) - min(ref) over the compared pixels
  double nrmse = 0;       // rms / range
  double psnr_db = 0;     // 20 log10(range / rms), decibels
};

// Compares `a` with `reference`. `mask`, when not empty, has width * height
// entries (row-major like Image) and selects the pixels where it is non-zero.
// Throws fwvr::Error for images of different sizes, a mask of the wrong size
// or an empty selection.
ImageErrors compare_images(const Image& a, const Image& reference, std::span<const std::uint8_t> mask = {});

// The mask of the object: 1 where reference > fraction * max(reference), so
// that an error is averaged over the object, not over the empty background
// around it (the accuracy charts and the tolerance study use 1 %).
std::vector<std::uint8_t> object_mask(const Image& reference, double fraction = 0.01);

// Shorthands for the fields of compare_images().
double nrmse(const Image& a, const Image& reference, std::span<const std::uint8_t> mask = {});
double psnr(const Image& a, const Image& reference, std::span<const std::uint8_t> mask = {});
double max_abs_error(const Image& a, const Image& reference, std::span<const std::uint8_t> mask = {});

}  // namespace fwvr
