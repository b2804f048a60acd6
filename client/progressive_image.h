#pragma once
// ProgressiveImage: the client's picture of one view. Keeps the
// full-resolution Fourier accumulator (M x M half array), adds each arriving
// band with the nonpyramidal FWR, and synthesises the current stage with one
// c2r inverse FFT. Stage s (0 = approximation only, s = 1..J after the
// details of level J - s + 1) is what the viewer shows.

#include "client/fourier_wavelet_reconstruction.h"
#include "common/image.h"
#include "common/image_synthesis.h"
#include "common/quantised_band.h"

namespace fwvr {

class ProgressiveImage {
 public:
  ProgressiveImage(const FilterBank& bank, int levels, FftEffort effort = FftEffort::kEstimate);

  // Adds one band (dequantised or exact). Bands of one level may come in any
  // order; throws fwvr::Error for a level/kind/size that does not belong here.
  void add(const QuantisedBand& band);
  void add(int level, BandKind kind, const HalfSpectrum& band);

  // The current picture: c2r(accumulator) / M^2.
  Image image();
  const HalfSpectrum& accumulator() const { return acc_; }
  // Finest level whose three details have all arrived (J + 1 when none).
  int finest_complete_level() const;
  bool has_approximation() const { return have_approx_; }
  void reset();

 private:
  NonpyramidalReconstructor reconstructor_;
  ImageSynthesiser synthesiser_;
  HalfSpectrum acc_;
  bool have_approx_ = false;
  std::vector<int> details_seen_;  // bitmask of D1..D3 per level
};

}  // namespace fwvr
