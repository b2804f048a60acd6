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
  // The pieces of a 3-D transform done axis by axis (Spectrum::build prunes
  // and fuses them), one thread each, in place, sizes in complex elements:
  // * r2c_1d_in_place: one real-to-complex transform of length n; its real
  //   input is floats [0, n) of the array, its output elements [0, n/2 + 1)
  //   the same bytes (execute_r2c(reinterpret_cast<float*>(a), a)).
  // * c2c_1d_many_in_place: `howmany` complex transforms of length n, the
  //   elements of transform t at a[t dist + j stride], j in [0, n)
  //   (execute_c2c(a, a)); sign -1 forward, +1 backward.
  // Planned on a scratch mapping of the same span in which only the pages a
  // measuring planner writes get memory (a z-axis plan over a 1 GiB array
  // costs a few MiB); executed on arrays whose start is 32-byte aligned.
  static FftPlan r2c_1d_in_place(int n, FftEffort effort);
  static FftPlan c2c_1d_many_in_place(int n, int howmany, int stride, int dist, int sign, FftEffort effort);
  // The two 1-D passes of a c2r_2d(n, n1), planned apart (FFTW's estimate
  // plan of the 2-D c2r is "rdft2-rank>=2/1": this c2c on the columns in
  // place, then this c2r on the rows), so that the column pass can read an
  // input that must be kept (out of place, no copy of it):
  // * c2c_1d_many: `howmany` complex transforms of length n, out of place,
  //   the elements of transform t at in[t dist + j stride] and
  //   out[t dist + j stride], j in [0, n); the input is kept. Sign as c2c_2d.
  // * c2r_1d_many: `howmany` complex-to-real transforms of length n, input
  //   rows of n/2 + 1 complex at in + t in_dist (destroyed), output rows of
  //   n floats at out + t out_dist.
  // Planned on aligned arrays: executed only on arrays with
  // fftw_simd_aligned() (FFTW's new-array rule).
  static FftPlan c2c_1d_many(int n, int howmany, int stride, int dist, int sign, FftEffort effort);
  static FftPlan c2r_1d_many(int n, int howmany, int in_dist, int out_dist, FftEffort effort);
  // Complex-to-real 2-D, out of place: in n0*(n1/2+1) complex (destroyed), out n0*n1.
  static FftPlan c2r_2d(int n0, int n1, FftEffort effort, int threads = 1);
  // Complex-to-complex 2-D, out of place; sign -1 forward (FFTW_FORWARD), +1 backward.
  static FftPlan c2c_2d(int n0, int n1, int sign, FftEffort effort, int threads = 1);

  void execute_r2c(float* in, cfloat* out) const;
  void execute_c2r(cfloat* in, float* out) const;
  void execute_c2c(cfloat* in, cfloat* out) const;

  explicit operator bool() const { return plan_ != nullptr; }

  // FFTW's description of the plan (fftwf_sprint_plan: the solvers and
  // sizes, nested), e.g. to check that two plans compute the same way.
  std::string description() const;

 private:
  explicit FftPlan(fftwf_plan p) : plan_(p) {}
  fftwf_plan plan_ = nullptr;
};

// Whether FFTW's plan `whole` of a c2r_2d(n0, n1) is its "rdft2-rank>=2/1"
// (the columns' c2c in place, then the rows' c2r) made of exactly the
// solvers of `columns` (c2c_1d_many(n0, n1/2+1, n1/2+1, 1, +1)) and `rows`
// (c2r_1d_many(n1, n0, n1/2+1, n1)), by their descriptions: then the two
// compute the same floats as `whole`, the columns out of place.
bool c2r_2d_is_split(const FftPlan& whole, const FftPlan& columns, const FftPlan& rows);

// An array FFTW's new-array execute functions accept for a plan made on
// fftwf_malloc'd arrays (fftwf_alignment_of 0: SIMD alignment).
inline bool fftw_simd_aligned(const void* p) {
  return fftwf_alignment_of(static_cast<float*>(const_cast<void*>(p))) == 0;
}

// Smallest n' >= n whose prime factors are all in {2, 3, 5, 7} and that is
// even (the slice and image code assume even lengths). FFTW is fast on such
// sizes; a large prime factor (614 = 2 * 307) is ~20x slower.
int next_fast_size(int n);

}  // namespace fwvr
