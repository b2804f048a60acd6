#pragma once
// ImageSynthesiser: HalfSpectrum -> Image, the one inverse FFT of a view
// (server reference path and client refinement alike). img = c2r(X) / L^2,
// see common/half_spectrum.h. Owns its plan and a scratch copy of the input
// (FFTW's multi-dimensional c2r destroys its input). One instance per thread.

#include "common/fft.h"
#include "common/half_spectrum.h"
#include "common/image.h"

namespace fwvr {

class ImageSynthesiser {
 public:
  explicit ImageSynthesiser(int size, FftEffort effort = FftEffort::kEstimate, int threads = 1);
  int size() const { return size_; }
  // Writes the L x L image of `spectrum` (whose size must equal size()).
  void synthesise(const HalfSpectrum& spectrum, Image& out);
  Image synthesise(const HalfSpectrum& spectrum);

 private:
  int size_;
  FftPlan plan_;
  AlignedVector<cfloat> scratch_;
  AlignedVector<float> real_;
};

}  // namespace fwvr
