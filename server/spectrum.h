#pragma once
// Spectrum: the padded, centred 3-D DFT of a volume, kept for all views.
//
// Preprocessing (build):
//  1. pad each axis to P_i = next_fast_size(ceil((1 + pad) N_i)) with zeros;
//  2. centre: voxel (i, j, k) goes to padded index ((i - N_x/2) mod P_x, ...),
//     so the volume's centre is at index 0 and the spectrum has no phase ramp;
//  3. multiply by the kernel's spatial weight w(x) once (premultiplication
//     1/khat, and for the cubic B-spline its interpolation prefilter, which
//     on a periodic DFT grid is exactly the spatial weight
//     3 / (2 + cos(2 pi x_i / P_i)) per axis);
//  4. r2c 3-D FFT with FFTW dims (P_z, P_y, P_x): x is the fast, halved axis;
//     F[kz][ky][kx], kx in [0, P_x/2];
//  5. store in the ghosted layout of server/spectrum_storage.h as float32,
//     int16 (the paper: one linear map of every component to the full range
//     of short, decoded with one multiply and one add) or half (fp16 of
//     F / global scale, relative precision 2^-11 over the spectrum's whole
//     dynamic range); both two-byte maps from the measured component range,
//     encoded in place into the FFT's array, whose upper half is then
//     unmapped (peak memory: that array alone, 8 bytes an element).
// Frequency convention: F[k] = sum_n f[n] exp(-2 pi i k.n / P) with n the
// centred (signed) index, so at world frequency w (cycles per world unit) the
// index is kappa_i = P_i s_i w_i. Values at negative kx come from
// F(-k) = conj(F(k)); the DFT is periodic in every index.

#include <array>
#include <cstddef>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "common/fft.h"
#include "server/volume.h"
#include "server/interpolation_kernel.h"
#include "server/spectrum_storage.h"

namespace fwvr {

struct SpectrumOptions {
  double pad = 0.2;                                   // zero padding fraction, >= 0
  SpectrumStorage storage = SpectrumStorage::kFloat32;
  KernelSpec kernel;                                  // fixes weights and ghost width
  int threads = 0;                                    // 0: default_thread_count()
  FftEffort effort = FftEffort::kEstimate;
  // FFTW wisdom file (empty: none): read before planning, rewritten after,
  // so a kMeasure plan is measured once per size and machine.
  std::string fft_wisdom;
  // Called as each step of the build starts, with a name of
  // kSpectrumBuildSteps in order (for a 512^3 volume they take seconds each).
  std::function<void(const char* step)> progress;
};

inline constexpr const char* kSpectrumBuildSteps[] = {"plan", "pad", "fft", "store"};

// Times of one build (ms), for the tool's report and the benchmarks. The
// FFT is pruned and fused with the other steps (server/spectrum.cpp), so the
// steps share its work: pad_ms covers allocating the in-place FFT array and
// the pass that pads, centres and weights the volume into it (its first
// touch) and transforms each plane along x and y; fft_ms the pass of the
// z transforms, which also fills the ghost columns and, for two-byte
// storage, measures the component range; store_ms the in-place encoding
// into two-byte storage and the unmapping of the freed half (near 0 for
// float32). weight_ms is 0 (the weight is
// fused into the pad; kept for the reports' columns). Plans are made
// before, untimed.
struct SpectrumBuildStats {
  double pad_ms = 0, weight_ms = 0, fft_ms = 0, store_ms = 0;
};

// Sizes known before a build (the method choice, server/method_choice.h,
// compares them with a memory limit; padded_dims_for below gives the dims):
// the bytes the stored spectrum of padded dims P holds in `storage` (ghost
// columns included, offset tables not), and the machine's physical memory.
size_t spectrum_stored_bytes(const std::array<int, 3>& padded, SpectrumStorage storage);
size_t physical_memory_bytes();

class Spectrum;

// P_i = next_fast_size(ceil((1 + pad) N_i)), the padded dims a build with
// this pad gives. Throws fwvr::Error past the longest supported axis.
std::array<int, 3> padded_dims_for(const std::array<int, 3>& N, double pad);

// A kernel checked against one spectrum (its spatial weight and width match
// what the spectrum was built for) and resolved (oversampling 0 replaced by
// the spectrum's), with its tap polynomials: what slice extraction takes, so
// the check and the polynomial fit happen once per view plan, not per slice.
// Made only by Spectrum::slice_kernel; it refers to that spectrum, which
// must stay in place (not be moved from) while the kernel is used.
class SliceKernel {
 public:
  const Spectrum& spectrum() const { return *spectrum_; }
  const KernelSpec& spec() const { return spec_; }
  const TapPolynomials& taps() const { return taps_; }

 private:
  friend class Spectrum;
  SliceKernel(const Spectrum& spectrum, const KernelSpec& spec)
      : spectrum_(&spectrum), spec_(spec), taps_(make_tap_polynomials(spec)) {}
  const Spectrum* spectrum_;
  KernelSpec spec_;
  TapPolynomials taps_;
};

class Spectrum {
 public:
  // Throws fwvr::Error for a negative or non-finite pad, an empty volume, or a
  // padded size over the memory limit.
  static Spectrum build(const Volume& volume, const SpectrumOptions& options,
                        SpectrumBuildStats* stats = nullptr);

  // A spectrum over values someone else owns, as a spectrum file holds them
  // (server/spectrum_file.h): the volume's dims and spacing, the build's
  // options, the storage's decoding map and `value_bytes` raw values laid
  // out for the padded dims those options give (StoredSpectrum's borrowing
  // constructor), and the storage error the build measured (storage_error()).
  // Throws fwvr::Error when the parts do not fit together.
  static Spectrum from_stored(const std::array<int, 3>& volume_dims, const std::array<double, 3>& spacing,
                              const SpectrumOptions& options, float scale, float offset,
                              std::shared_ptr<const void> owner, const void* values, size_t value_bytes,
                              double storage_error);

  Spectrum(Spectrum&&) noexcept;
  Spectrum& operator=(Spectrum&&) noexcept;
  ~Spectrum();

  const std::array<int, 3>& volume_dims() const;     // N
  const std::array<int, 3>& padded_dims() const;     // P
  const std::array<double, 3>& spacing() const;      // s (world units)
  double voxel_volume() const;
  // The options of the build, the kernel resolved (its oversampling filled in).
  const SpectrumOptions& options() const;
  // True when `kernel` can be evaluated on this spectrum: its spatial weight
  // (premultiplication / prefilter) and width match what was built.
  bool supports(const KernelSpec& kernel) const;
  // `kernel` checked and resolved for this spectrum. Throws fwvr::Error,
  // naming both kernels, when it is not supported.
  SliceKernel slice_kernel(const KernelSpec& kernel) const;
  // The same, empty when `kernel` is not supported (callers with their own
  // error path: the view planner).
  std::optional<SliceKernel> try_slice_kernel(const KernelSpec& kernel) const;
  // sigma = min_i P_i / N_i, what KB/ES kernels with oversampling 0 are tuned for.
  double oversampling() const;
  // `kernel` with oversampling 0 replaced by oversampling().
  KernelSpec resolve(KernelSpec kernel) const;
  size_t bytes_held() const;                          // the stored spectrum, all ghosts included
  // What two-byte storage lost, measured while storing: the relative rms
  // error sqrt(sum |stored - F|^2 / sum |F|^2) over the whole spectrum
  // (by Parseval also over the padded, weighted volume); 0 for float32.
  double storage_error() const;

  // F at an integer index (any integer: wraps periodically, uses Hermitian
  // symmetry for kx outside [0, P_x/2]). For tests and the direct paths.
  cfloat at(int kx, int ky, int kz) const;

  // The stored layout and its decoding (server/spectrum_storage.h), for the
  // slice extractor and the storage tests.
  const StoredSpectrum& stored() const;

 private:
  struct Impl;
  explicit Spectrum(std::unique_ptr<Impl> impl);
  static std::unique_ptr<Impl> describe(const std::array<int, 3>& dims, const std::array<double, 3>& spacing,
                                        const SpectrumOptions& options);
  std::unique_ptr<Impl> impl_;
};

}  // namespace fwvr
