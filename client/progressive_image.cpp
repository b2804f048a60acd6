#include "client/progressive_image.h"

#include <cassert>

#include "client/dequantiser.h"
#include "common/error.h"

namespace fwvr {
namespace {

int checked_levels(int levels) {
  require(levels >= 1, "progressive image: needs at least one wavelet level, got " + std::to_string(levels));
  return levels;
}

}  // namespace

ProgressiveImage::ProgressiveImage(const FilterBank& bank, int levels, FftEffort effort)
    : reconstructor_(bank, checked_levels(levels)),
      synthesiser_(bank.size, effort),
      acc_(bank.size),
      details_seen_(levels + 1, 0) {}

void ProgressiveImage::add(const QuantisedBand& band) {
  add(band.level, band.kind, dequantise_band(band));
}

bool ProgressiveImage::has_band(int level, BandKind kind) const {
  if (kind == BandKind::kApproximation) return have_approx_ && level == levels();
  const int k = static_cast<int>(kind);
  if (level < 1 || level > levels() || k < 1 || k > 3) return false;
  return (details_seen_[level] >> (k - 1)) & 1;
}

void ProgressiveImage::add(int level, BandKind kind, const HalfSpectrum& band) {
  require(!has_band(level, kind), "progressive image: band D" + std::to_string(static_cast<int>(kind)) +
                                      " of level " + std::to_string(level) + " has already arrived");
  add_change(level, kind, band);
}

void ProgressiveImage::add_change(int level, BandKind kind, const HalfSpectrum& band) {
  const int k = static_cast<int>(kind);
  assert(k >= 0 && k <= 3);  // an enum value: checked where it came from the wire
  // The reconstructor refuses a level or size that does not belong to this
  // view before it adds anything (the one check of these).
  reconstructor_.add(acc_, level, kind, band);
  if (kind == BandKind::kApproximation) have_approx_ = true;
  else details_seen_[level] |= 1 << (k - 1);
}

Image ProgressiveImage::image() { return synthesiser_.synthesise(acc_); }

int ProgressiveImage::finest_complete_level() const {
  int j = levels() + 1;
  while (j - 1 >= 1 && details_seen_[j - 1] == 7) --j;
  return j;
}

int ProgressiveImage::stage() const {
  return have_approx_ ? levels() + 1 - finest_complete_level() : -1;
}

void ProgressiveImage::reset() {
  acc_.fill_zero();
  have_approx_ = false;
  std::fill(details_seen_.begin(), details_seen_.end(), 0);
}

}  // namespace fwvr
