#pragma once
// RAII around FFTW (single precision).
//
// * AlignedVector<T>: std::vector whose storage comes from fftwf_malloc, so
//   every array handed to a plan has FFTW's SIMD alignment and the
//   new-array execute functions (fftwf_execute_dft_r2c & co) are legal on it.
// * FftPlan: a move-only owner of one fftwf_plan. Plans are made on scratch
//   arrays of the right size (FFTW_MEASURE overwrites its arrays), under one
//   process-wide mutex (the FFTW planner is not thread-safe), and executed on
//   the caller's arrays; execution itself is thread-safe.
//
// Conventions (FFTW's): forward transforms are unnormalised,
//   X[k] = sum_n x[n] exp(-2 pi i k.n / N);
// inverse ones too, so c2r(r2c(x)) = (prod N) x. Arrays are row-major, the
// last dimension fastest; a real-to-complex transform of n0 x n1 x n2 keeps
// n0 x n1 x (n2/2 + 1) complex values (the Hermitian half in the last axis).
// c2r transforms of rank > 1 destroy their input: callers pass a scratch copy.

#include <complex>
#include <cstddef>
#include <memory>
#include <new>
#include <string>
#include <vector>

#include <fftw3.h>

namespace fwvr {

using cfloat = std::complex<float>;

// a * b without std::complex's NaN-recovery branch (C99 Annex G: operator*
// calls __mulsc3 when the plain product is NaN), so loops over it vectorise.
inline cfloat mul(cfloat a, cfloat b) {
  return {a.real() * b.real() - a.imag() * b.imag(), a.real() * b.imag() + a.imag() * b.real()};
}

template <class T>
struct FftwAllocator {
  using value_type = T;
  FftwAllocator() = default;
  template <class U>
  FftwAllocator(const FftwAllocator<U>&) noexcept {}
  T* allocate(std::size_t n) {
    if (n > static_cast<std::size_t>(-1) / sizeof(T)) throw std::bad_array_new_length();
    void* p = fftwf_malloc(n * sizeof(T));
    if (!p && n) throw std::bad_alloc();
    return static_cast<T*>(p);
  }
  void deallocate(T* p, std::size_t) noexcept { fftwf_free(p); }
  template <class U>
  bool operator==(const FftwAllocator<U>&) const noexcept { return true; }
};

template <class T>
using AlignedVector = std::vector<T, FftwAllocator<T>>;

// Planner effort. kEstimate plans instantly; kMeasure times candidates (a few
// hundred ms for a 3-D plan) and is what benchmarks and the server use.
enum class FftEffort { kEstimate, kMeasure };

// Process-wide FFTW set-up: threads (fftwf_init_threads, once) and an optional
// wisdom file, imported now and exported by save_fft_wisdom().
void init_fft(const std::string& wisdom_path = "");
void save_fft_wisdom();

class FftPlan {
 public:
  FftPlan() = default;
  ~FftPlan();
  FftPlan(FftPlan&& other) noexcept;
  FftPlan& operator=(FftPlan&& other) noexcept;
  FftPlan(const FftPlan&) = delete;
  FftPlan& operator=(const FftPlan&) = delete;

  // Real-to-complex 3-D, out of place: in n0*n1*n2 floats, out n0*n1*(n2/2+1).
  static FftPlan r2c_3d(int n0, int n1, int n2, FftEffort effort, int threads = 1);
  // Real-to-complex 3-D in place on padded rows: one array of n0*n1*row
  // complex values; row r's complex output occupies elements
  // [r row + offset, r row + offset + n2/2 + 1), its real input (n2 floats)
  // the same bytes; execute_r2c(reinterpret_cast<float*>(a + offset),
  // a + offset). row = n2/2 + 1, offset 0 is FFTW's plain in-place layout.
  // The array's start and offset must keep the alignment fftwf_malloc gives
  // (offset and row multiples of 4 elements keep 32 bytes).
  static FftPlan r2c_3d_in_place_rows(int n0, int n1, int n2, int row, int offset, FftEffort effort,
                                      int threads = 1);
  // Complex-to-real 2-D, out of place: in n0*(n1/2+1) complex (destroyed), out n0*n1.
  static FftPlan c2r_2d(int n0, int n1, FftEffort effort, int threads = 1);
  // Complex-to-complex 2-D, out of place; sign -1 forward (FFTW_FORWARD), +1 backward.
  static FftPlan c2c_2d(int n0, int n1, int sign, FftEffort effort, int threads = 1);

  void execute_r2c(float* in, cfloat* out) const;
  void execute_c2r(cfloat* in, float* out) const;
  void execute_c2c(cfloat* in, cfloat* out) const;

  explicit operator bool() const { return plan_ != nullptr; }

 private:
  explicit FftPlan(fftwf_plan p) : plan_(p) {}
  fftwf_plan plan_ = nullptr;
};

// Smallest n' >= n whose prime factors are all in {2, 3, 5, 7} and that is
// even (the slice and image code assume even lengths). FFTW is fast on such
// sizes; a large prime factor (614 = 2 * 307) is ~20x slower.
int next_fast_size(int n);

}  // namespace fwvr
