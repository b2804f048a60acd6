#pragma once
// HalfSpectrum: the Hermitian half of the 2-D DFT of a real L x L image, the
// array every stage of fwvr passes around (extracted slice, approximation and
// detail bands, the client's accumulator).
//
// Layout is FFTW's c2r input for an L x L image stored row-major (row r, column
// c, row 0 at the top): element (k1, k2) with column frequency k1 in [0, L/2]
// and row frequency k2 in [0, L) (k2 >= L/2 stands for k2 - L) lives at
// data[k2 * (L/2 + 1) + k1]. The other half follows from the image being real:
//   X[k1, k2] = conj(X[(L - k1) mod L, (L - k2) mod L]).
// Normalisation: X is the unnormalised forward DFT of the image,
//   X[k1, k2] = sum_{r,c} img[r][c] exp(-2 pi i (k1 c + k2 r) / L),
// so img = c2r(X) / L^2.

#include <cassert>

#include "common/error.h"
#include "common/fft.h"

namespace fwvr {

class HalfSpectrum {
 public:
  HalfSpectrum() = default;
  // Zero-filled; L must be even and >= 2.
  explicit HalfSpectrum(int size) : size_(size) {
    require(size >= 2 && size % 2 == 0, "half spectrum size must be even and >= 2");
    data_.assign(static_cast<size_t>(size) * width(), cfloat(0.f, 0.f));
  }

  int size() const { return size_; }           // L
  int width() const { return size_ / 2 + 1; }  // stored columns
  size_t count() const { return data_.size(); }
  bool empty() const { return data_.empty(); }

  cfloat* data() { return data_.data(); }
  const cfloat* data() const { return data_.data(); }
  cfloat* row(int k2) { return data_.data() + static_cast<size_t>(k2) * width(); }
  const cfloat* row(int k2) const { return data_.data() + static_cast<size_t>(k2) * width(); }

  // Stored element, 0 <= k1 <= L/2, 0 <= k2 < L.
  cfloat& operator()(int k1, int k2) {
    assert(k1 >= 0 && k1 <= size_ / 2 && k2 >= 0 && k2 < size_);
    return data_[static_cast<size_t>(k2) * width() + k1];
  }
  cfloat operator()(int k1, int k2) const {
    assert(k1 >= 0 && k1 <= size_ / 2 && k2 >= 0 && k2 < size_);
    return data_[static_cast<size_t>(k2) * width() + k1];
  }

  // Full-array element for any 0 <= k1, k2 < L, by Hermitian symmetry.
  cfloat full(int k1, int k2) const {
    if (k1 <= size_ / 2) return (*this)(k1, k2);
    return std::conj((*this)(size_ - k1, (size_ - k2) % size_));
  }

  void fill_zero() { std::fill(data_.begin(), data_.end(), cfloat(0.f, 0.f)); }

 private:
  int size_ = 0;
  AlignedVector<cfloat> data_;
};

}  // namespace fwvr
