#pragma once
// ProgressiveImage: the client's picture of one view. Keeps the
// full-resolution Fourier accumulator (M x M half array), adds each arriving
// band with the nonpyramidal FWR, and synthesises the current stage with one
// c2r inverse FFT. Stage s (0 = approximation only, s = 1..J after the
// details of level J - s + 1) is what the viewer shows.
//
// Bands are accepted in any order: the accumulator is a sum of independent
// contributions, so a detail arriving before the approximation (or levels out
// of order) changes only what the intermediate pictures show, never the final
// one. Refused with fwvr::Error, before anything is added: an approximation
// whose level is not J, a detail level outside 1..J, a band whose size is not
// M / 2^level, and a band that has already arrived (adding it twice would
// double its contribution). The kind is an enum value (the wire checks it:
// common/wire.h), asserted here.

#include <vector>

#include "client/fourier_wavelet_reconstruction.h"
#include "common/image.h"
#include "common/image_synthesis.h"
#include "common/quantised_band.h"

namespace fwvr {

class ProgressiveImage {
 public:
  // levels >= 1 and allowed by check_levels for bank.size.
  ProgressiveImage(const FilterBank& bank, int levels, FftEffort effort = FftEffort::kEstimate);

  // Adds one band (dequantised or exact). Bands of one level may come in any
  // order; throws fwvr::Error for a level/kind/size that does not belong here.
  void add(const QuantisedBand& band);
  void add(int level, BandKind kind, const HalfSpectrum& band);
  // Adds a change to a band (the coded stream refines each band many times,
  // client/band_decoder.h): the FWR is linear, so the sum of a band's changes
  // has the contribution of the band itself. Marks the band as arrived; the
  // same checks as add() except the arrived-once rule.
  void add_change(int level, BandKind kind, const HalfSpectrum& change);

  // The current picture: c2r(accumulator) / M^2.
  Image image();
  const HalfSpectrum& accumulator() const { return acc_; }
  int size() const { return reconstructor_.size(); }
  int levels() const { return reconstructor_.levels(); }
  // Smallest j such that all three details of every level j..J have arrived
  // (J + 1 when level J is incomplete).
  int finest_complete_level() const;
  // Stage reached: -1 before the approximation, else J + 1 - finest_complete_level().
  int stage() const;
  bool has_approximation() const { return have_approx_; }
  bool has_band(int level, BandKind kind) const;
  void reset();

 private:
  NonpyramidalReconstructor reconstructor_;
  ImageSynthesiser synthesiser_;
  HalfSpectrum acc_;
  bool have_approx_ = false;
  std::vector<int> details_seen_;  // bitmask of D1..D3 (bit kind - 1) per level, index 1..J
};

}  // namespace fwvr
