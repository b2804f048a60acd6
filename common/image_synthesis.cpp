#include "common/image_synthesis.h"

#include <algorithm>

#include "common/error.h"

namespace fwvr {

ImageSynthesiser::ImageSynthesiser(int size, FftEffort effort, int threads)
    : size_(size),
      plan_(FftPlan::c2r_2d(size, size, effort, threads)),
      scratch_(static_cast<size_t>(size) * (size / 2 + 1)),
      real_(static_cast<size_t>(size) * size) {}

void ImageSynthesiser::synthesise(const HalfSpectrum& spectrum, Image& out) {
  require(spectrum.size() == size_, "image synthesis: spectrum size does not match the plan");
  std::copy(spectrum.data(), spectrum.data() + spectrum.count(), scratch_.begin());
  plan_.execute_c2r(scratch_.data(), real_.data());
  if (out.width != size_ || out.height != size_) out = Image(size_, size_);
  const float norm = 1.0f / (static_cast<float>(size_) * static_cast<float>(size_));
  std::transform(real_.begin(), real_.end(), out.pixels.begin(), [norm](float x) { return x * norm; });
}

Image ImageSynthesiser::synthesise(const HalfSpectrum& spectrum) {
  Image out(size_, size_);
  synthesise(spectrum, out);
  return out;
}

}  // namespace fwvr
