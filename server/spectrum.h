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
//  5. store as float32, int16 (the paper: one linear map of every component to
//     the full range of short, decoded with one multiply and one add) or
//     half (fp16 of F / global scale, relative precision 2^-11 over the
//     spectrum's whole dynamic range).
// Frequency convention: F[k] = sum_n f[n] exp(-2 pi i k.n / P) with n the
// centred (signed) index, so at world frequency w (cycles per world unit) the
// index is kappa_i = P_i s_i w_i. Values at negative kx come from
// F(-k) = conj(F(k)); the DFT is periodic in every index.

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Imath/half.h>

#include "common/fft.h"
#include "server/volume.h"
#include "server/interpolation_kernel.h"

namespace fwvr {

enum class SpectrumStorage { kFloat32, kInt16, kHalf };

SpectrumStorage parse_storage(const std::string& name);  // "float", "int16", "half"
std::string storage_name(SpectrumStorage storage);
std::vector<std::string> storage_names();

struct SpectrumOptions {
  double pad = 0.2;                                   // zero padding fraction, >= 0
  SpectrumStorage storage = SpectrumStorage::kFloat32;
  KernelSpec kernel;                                  // fixes weights and ghost width
  int threads = 0;                                    // 0: default_thread_count()
  FftEffort effort = FftEffort::kEstimate;
};

// Times of one build (ms), for the tool's report and the benchmarks. pad_ms
// includes allocating and first touching the FFT input and output arrays;
// fft_ms is the r2c execution alone (the plan is made before, untimed);
// store_ms covers the range scan, quantisation and the ghost columns.
struct SpectrumBuildStats {
  double pad_ms = 0, weight_ms = 0, fft_ms = 0, store_ms = 0;
};

class Spectrum {
 public:
  // Throws fwvr::Error for a negative or non-finite pad, an empty volume, or a
  // padded size over the memory limit.
  static Spectrum build(const Volume& volume, const SpectrumOptions& options,
                        SpectrumBuildStats* stats = nullptr);

  Spectrum(Spectrum&&) noexcept;
  Spectrum& operator=(Spectrum&&) noexcept;
  ~Spectrum();

  const std::array<int, 3>& volume_dims() const;     // N
  const std::array<int, 3>& padded_dims() const;     // P
  const std::array<double, 3>& spacing() const;      // s (world units)
  double voxel_volume() const;
  const SpectrumOptions& options() const;
  // True when `kernel` can be evaluated on this spectrum: its spatial weight
  // (premultiplication / prefilter) and width match what was built.
  bool supports(const KernelSpec& kernel) const;
  // sigma = min_i P_i / N_i, what KB/ES kernels with oversampling 0 are tuned for.
  double oversampling() const;
  // `kernel` with oversampling 0 replaced by oversampling().
  KernelSpec resolve(KernelSpec kernel) const;
  size_t bytes_held() const;                          // the stored spectrum, all ghosts included

  // F at an integer index (any integer: wraps periodically, uses Hermitian
  // symmetry for kx outside [0, P_x/2]). For tests and the direct paths.
  cfloat at(int kx, int ky, int kz) const;

  struct Impl;
  const Impl& impl() const { return *impl_; }

 private:
  explicit Spectrum(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Stored layout, shared with the slice extractor (server/slice_extractor.cpp).
// Rows (kz, ky), kz in [0, P_z), ky in [0, P_y), each of row_len = P_x/2 + 1 + 2G
// complex values for kx in [-G, P_x/2 + G]: the columns outside [0, P_x/2] are
// ghosts filled by Hermitian symmetry and periodicity, so a tap window of width
// W <= kMaxKernelWidth around any kx in [0, P_x/2] needs no test. ky and kz wrap
// through tables: element of (kx, ky, kz), -G <= ky < P_y + G (same for kz),
//   z_offset[kz + G] + y_offset[ky + G] + (kx + G).
// Decoding: float32 is F itself; int16 stores each component c as
// q = round((c - offset) / scale), decoded c = q scale + offset (offset a whole
// number of steps, so 0 decodes to 0); half stores
// c / scale (scale = max |component| / 2^15), decoded c = h scale.
struct Spectrum::Impl {
  static constexpr int kMaxKernelWidth = 8;
  static constexpr int kGhost = kMaxKernelWidth / 2 + 1;  // G

  std::array<int, 3> dims{};     // N
  std::array<int, 3> padded{};   // P
  std::array<double, 3> spacing{};
  SpectrumOptions options;
  int row_len = 0;
  AlignedVector<cfloat> f32;     // row_len * P_y * P_z, float32 storage
  AlignedVector<int16_t> i16;    // 2 per element (re, im), int16 storage
  AlignedVector<Imath::half> f16;  // 2 per element, half storage
  float scale = 1.f, offset = 0.f;
  std::vector<int> y_offset, z_offset;  // P + 2G + 1 entries each

  size_t element(int kx, int ky, int kz) const {
    return static_cast<size_t>(z_offset[kz + kGhost]) + y_offset[ky + kGhost] + (kx + kGhost);
  }
  // Decoded stored value at a stored element index.
  cfloat decode(size_t e) const {
    switch (options.storage) {
      case SpectrumStorage::kFloat32: return f32[e];
      case SpectrumStorage::kInt16:
        return {i16[2 * e] * scale + offset, i16[2 * e + 1] * scale + offset};
      case SpectrumStorage::kHalf:
        return {static_cast<float>(f16[2 * e]) * scale, static_cast<float>(f16[2 * e + 1]) * scale};
    }
    return {};
  }
};

}  // namespace fwvr
