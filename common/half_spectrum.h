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
#include <utility>

#include "common/error.h"
#include "common/fft.h"

namespace fwvr {

// Tag of the constructor that leaves the elements unset.
struct Uninitialized {};
inline constexpr Uninitialized kUninitialized{};

class HalfSpectrum {
 public:
  HalfSpectrum() = default;
  // Zero-filled; L must be even and >= 2.
  explicit HalfSpectrum(int size) : size_(size) {
    require(size >= 2 && size % 2 == 0, "half spectrum size must be even and >= 2");
    data_.assign(static_cast<size_t>(size) * width(), cfloat(0.f, 0.f));
  }
  // Elements left unset (whatever the allocator returns), for a caller that
  // writes every one of them before anything reads it: saves the serial
  // pass over L (L/2 + 1) elements that zero-filling costs (1 MiB for
  // L = 512, done again by the writer). Same size check.
  HalfSpectrum(int size, Uninitialized) : size_(size) {
    require(size >= 2 && size % 2 == 0, "half spectrum size must be even and >= 2");
    data_.resize(static_cast<size_t>(size) * width());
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
  // FftwAllocator whose element construction without arguments does
  // nothing (std::complex's default constructor would write zeros), so
  // that resize() leaves new elements unset; construction from a value
  // (assign, copies) is the usual one.
  template <class T>
  struct NoInitAllocator : FftwAllocator<T> {
    template <class U>
    struct rebind {
      using other = NoInitAllocator<U>;
    };
    NoInitAllocator() = default;
    template <class U>
    NoInitAllocator(const NoInitAllocator<U>&) noexcept {}
    template <class U>
    void construct(U*) noexcept {}
    template <class U, class... Args>
    void construct(U* p, Args&&... args) {
      ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
    }
  };

  int size_ = 0;
  std::vector<cfloat, NoInitAllocator<cfloat>> data_;
};

}  // namespace fwvr
