#include "server/spectrum.h"

#include <unistd.h>

#include <algorithm>
#include <cassert>
#include <chrono>
#include <cmath>
#include <complex>
#include <cstring>
#include <limits>
#include <mutex>

#include "common/error.h"
#include "common/parallel.h"
#include "common/timing.h"

namespace fwvr {

struct Spectrum::Impl {
  std::array<int, 3> dims{};     // N
  std::array<int, 3> padded{};   // P
  std::array<double, 3> spacing{};
  SpectrumOptions options;       // kernel resolved
  double sigma = 1;              // min_i P_i / N_i
  StoredSpectrum stored;
  double storage_error = 0;      // measured by store_with_ghosts
};

namespace {

using Clock = std::chrono::steady_clock;

int wrap(long long n, int p) {
  const long long r = n % p;
  return static_cast<int>(r < 0 ? r + p : r);
}

}  // namespace

size_t physical_memory_bytes() {
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
  if (pages <= 0 || page <= 0) return static_cast<size_t>(1) << 40;
  return static_cast<size_t>(pages) * static_cast<size_t>(page);
}

namespace {

std::string dims_text(const std::array<int, 3>& d) {
  return std::to_string(d[0]) + " x " + std::to_string(d[1]) + " x " + std::to_string(d[2]);
}

// The edge: options and volume as given by callers.
void check_input(const Volume& volume, const SpectrumOptions& options) {
  require(std::isfinite(options.pad) && options.pad >= 0,
          "spectrum: pad must be a finite number >= 0, got " + std::to_string(options.pad));
  check_kernel(options.kernel);
  require(options.kernel.width <= StoredSpectrum::kMaxKernelWidth, "spectrum: kernel wider than supported");
  const auto& N = volume.dims;
  require(N[0] > 0 && N[1] > 0 && N[2] > 0,
          "spectrum: volume '" + volume.name + "' is empty (" + dims_text(N) + ")");
  for (double s : volume.spacing)
    require(std::isfinite(s) && s > 0, "spectrum: voxel spacing must be finite and > 0");
}

// After the size checks, so an oversized request names its padded size.
void check_voxel_count(const Volume& volume) {
  require(volume.data.size() == volume.voxel_count(),
          "spectrum: volume '" + volume.name + "' holds " + std::to_string(volume.data.size()) +
              " values, its dimensions need " + std::to_string(volume.voxel_count()));
}

// Size checks before any allocation: element indices are int (the gather's
// offset tables), and the peak (the in-place FFT array, plus the stored copy
// for two-byte storage) must fit in 3/4 of physical memory.
void check_memory(const std::array<int, 3>& P, SpectrumStorage storage) {
  const int px = P[0], py = P[1], pz = P[2];
  const size_t stored_count = static_cast<size_t>(StoredSpectrum::row_length(px)) * py * pz;
  require(stored_count < static_cast<size_t>(std::numeric_limits<int>::max()),
          "spectrum: padded size " + dims_text(P) + " has too many elements for 32-bit offsets");
  // The FFT's array has the stored layout; float keeps it, two-byte storage
  // is encoded from it into a second array.
  const size_t peak = stored_count * sizeof(cfloat) +
                      (storage == SpectrumStorage::kFloat32 ? 0 : stored_count * StoredSpectrum::element_bytes(storage));
  const size_t limit = physical_memory_bytes() / 4 * 3;
  require(peak <= limit, "spectrum: padded size " + dims_text(P) + " needs " + std::to_string(peak >> 20) +
                             " MiB, over the limit of " + std::to_string(limit >> 20) + " MiB");
}

// Per-axis spatial weight w_a(x) at padded index x, t = (centred index) / P,
// over the volume's support (the weight of a voxel that exists); empty
// when the kernel needs none (unit weight).
std::array<std::vector<float>, 3> axis_weights(const KernelSpec& kernel, const std::array<int, 3>& N,
                                               const std::array<int, 3>& P) {
  const KernelSpec plain{KernelType::kTricubic, 4, false};
  std::array<std::vector<float>, 3> w;
  if (same_spatial_weight(kernel, plain)) return w;
  for (int a = 0; a < 3; ++a) {
    w[a].resize(P[a]);
    for (int x = 0; x < P[a]; ++x) {
      const int c = x <= P[a] / 2 ? x : x - P[a];  // signed centred index
      const bool inside = c >= -(N[a] / 2) && c < N[a] - N[a] / 2;
      w[a][x] = inside ? static_cast<float>(spatial_weight(kernel, double(c) / P[a])) : 0.f;
    }
  }
  return w;
}

// Steps 1-3 in one pass over the FFT's own array, which is also its first
// touch (every float of every row written once, rows spread over threads):
// pad, centre (voxel (i, j, k) -> ((i - Nx/2) mod Px, ...)) and weight
// (value f w_x w_y w_z, formed as f (w_y w_z w_x)). Rows are `stride`
// floats apart (2 row_len of the stored layout), x = 0 `offset` floats into
// its row (2 kGhostLeft); what is not volume is 0, the ghost columns too.
void pad_centre_weight(const Volume& volume, const std::array<std::vector<float>, 3>& w,
                       const std::array<int, 3>& P, size_t stride, size_t offset, float* grid, int threads) {
  const auto& N = volume.dims;
  const int px = P[0], py = P[1], pz = P[2];
  const int hx = N[0] / 2;
  const bool weighted = !w[0].empty();
  // Source index of padded index x along axis a, -1 outside the volume.
  auto source = [&](int a, int x) {
    const int c = x <= P[a] / 2 ? x : x - P[a];
    return c >= -(N[a] / 2) && c < N[a] - N[a] / 2 ? c + N[a] / 2 : -1;
  };
  parallel_for(0, pz, [&](int lo, int hi) {
    for (int z = lo; z < hi; ++z) {
      const int k = source(2, z);
      for (int y = 0; y < py; ++y) {
        float* line = grid + (static_cast<size_t>(z) * py + y) * stride;
        const int j = k < 0 ? -1 : source(1, y);
        if (j < 0) {
          std::memset(line, 0, sizeof(float) * stride);
          continue;
        }
        std::memset(line, 0, sizeof(float) * offset);
        float* row = line + offset;
        const float* src = volume.data.data() + volume.index(0, j, k);
        // i in [hx, Nx) -> i - hx; zeros; i in [0, hx) -> px - hx + i.
        const int right = N[0] - hx;
        if (!weighted) {
          std::memcpy(row, src + hx, sizeof(float) * right);
          std::memcpy(row + px - hx, src, sizeof(float) * hx);
        } else {
          const float wyz = w[1][y] * w[2][z];
          const float* wx = w[0].data();
          for (int x = 0; x < right; ++x) row[x] = src[hx + x] * (wyz * wx[x]);
          for (int x = px - hx; x < px; ++x) row[x] = src[x - (px - hx)] * (wyz * wx[x]);
        }
        std::memset(row + right, 0, sizeof(float) * (px - hx - right));
        std::memset(row + px, 0, sizeof(float) * (stride - offset - px));
      }
    }
  }, threads);
}

// [lo, hi] over every component the store will hold: the r2c half's real
// and imaginary parts, and -im (the ghost columns hold conjugates). `rows`
// rows of `hw` elements, `row` apart.
std::pair<float, float> component_range(const cfloat* out, size_t rows, int row, int hw, int threads) {
  float lo_c = std::numeric_limits<float>::max(), hi_c = -lo_c;
  std::mutex mu;
  const int chunks = 256;
  parallel_for(0, chunks, [&](int lo, int hi) {
    float l = std::numeric_limits<float>::max(), h = -l;
    for (size_t r = rows * lo / chunks; r < rows * hi / chunks; ++r)
      for (int x = 0; x < hw; ++x) {
        const cfloat c = out[r * row + x];
        const float re = c.real(), im = std::abs(c.imag());
        l = std::min({l, re, -im});
        h = std::max({h, re, im});
      }
    std::lock_guard<std::mutex> lock(mu);
    lo_c = std::min(lo_c, l);
    hi_c = std::max(hi_c, h);
  }, threads);
  return {lo_c, hi_c};
}

// Step 5: the r2c half (P_z x P_y rows of P_x/2 + 1, `row` elements apart
// from `out` on: the stored layout) into `stored` with its ghost columns,
// F(-g) and F(P_x/2 + g) from Hermitian symmetry. A float32 `stored` is
// the FFT's own array (its interior is already in place): only the ghosts
// are written, from the interior, which nothing writes. For two-byte
// storage it also measures what the encoding lost: returns
// sqrt(sum |decode(encode(F)) - F|^2 / sum |F|^2) over the full spectrum
// (interior kx counted twice: they stand for F(k) and F(-k)); 0 for float32.
double store_with_ghosts(const cfloat* out, int row, const std::array<int, 3>& P, StoredSpectrum& stored,
                         int threads) {
  const int px = P[0], py = P[1], pz = P[2];
  const int hw = px / 2 + 1;
  const bool in_place = stored.storage() == SpectrumStorage::kFloat32;
  const int right_ghosts = stored.row_len() - StoredSpectrum::kGhostLeft - hw;
  // Every ghost column lies in (P_x/2, P_x) after wrapping (all but tiny P_x):
  // each is a conjugate from the mirrored row, no index wraps per element.
  const bool mirrored_ghosts = px / 2 + std::max(StoredSpectrum::kGhostLeft, right_ghosts) < px;
  auto full = [&](int kx, int ky, int kz) -> cfloat {  // F at any index, from the r2c half
    kx = wrap(kx, px);
    ky = wrap(ky, py);
    kz = wrap(kz, pz);
    if (kx <= px / 2) return out[(static_cast<size_t>(kz) * py + ky) * row + kx];
    return std::conj(out[(static_cast<size_t>((pz - kz) % pz) * py + (py - ky) % py) * row + (px - kx)]);
  };
  const bool measure = stored.storage() != SpectrumStorage::kFloat32;
  std::mutex mu;
  double lost = 0, held = 0;
  parallel_for(0, pz, [&](int lo, int hi) {
    double l = 0, h = 0;
    for (int kz = lo; kz < hi; ++kz)
      for (int ky = 0; ky < py; ++ky) {
        const size_t e = stored.element(0, ky, kz);
        const cfloat* src = out + (static_cast<size_t>(kz) * py + ky) * row;
        const double row_lost = in_place ? 0.0 : stored.encode_row(e, src, hw);
        if (measure) {
          // Interior kx twice; kx = 0 and (even P_x) kx = P_x / 2 once.
          auto err = [&](int kx) {
            return std::norm(std::complex<double>(stored.decode(e + kx)) - std::complex<double>(src[kx]));
          };
          l += 2 * row_lost - err(0) - (px % 2 == 0 ? err(hw - 1) : 0.0);
          double row_held = 0;
          for (int kx = 0; kx < hw; ++kx) row_held += std::norm(std::complex<double>(src[kx]));
          h += 2 * row_held - std::norm(std::complex<double>(src[0])) -
               (px % 2 == 0 ? std::norm(std::complex<double>(src[hw - 1])) : 0.0);
        }
        if (mirrored_ghosts) {
          // F(-g) = conj F(g, -ky, -kz), F(P_x/2 + g) = conj F(P_x - P_x/2 - g, -ky, -kz):
          // both from the one mirrored row.
          const cfloat* mirror = out + (static_cast<size_t>((pz - kz) % pz) * py + (py - ky) % py) * row;
          for (int g = 1; g <= StoredSpectrum::kGhostLeft; ++g) stored.encode(e - g, std::conj(mirror[g]));
          for (int g = 1; g <= right_ghosts; ++g) stored.encode(e + px / 2 + g, std::conj(mirror[px - px / 2 - g]));
        } else {
          for (int g = 1; g <= StoredSpectrum::kGhostLeft; ++g) stored.encode(e - g, full(-g, ky, kz));
          for (int g = 1; g <= right_ghosts; ++g) stored.encode(e + px / 2 + g, full(px / 2 + g, ky, kz));
        }
      }
    std::lock_guard<std::mutex> lock(mu);
    lost += l;
    held += h;
  }, threads);
  return held > 0 ? std::sqrt(lost / held) : 0.0;
}

}  // namespace

// P_i = next_fast_size(ceil((1 + pad) N_i)); the 1e-9 keeps 1.2 * 20 at 24
// despite binary rounding of 1.2.
std::array<int, 3> padded_dims_for(const std::array<int, 3>& N, double pad) {
  constexpr double kMaxLength = 1 << 16;
  std::array<int, 3> P{};
  for (int a = 0; a < 3; ++a) {
    const double want = std::ceil((1 + pad) * N[a] - 1e-9);
    require(want <= kMaxLength, "spectrum: padded length " + std::to_string(want) + " along axis " +
                                    std::to_string(a) + " exceeds " + std::to_string(int(kMaxLength)));
    P[a] = next_fast_size(static_cast<int>(want));
  }
  return P;
}

size_t spectrum_stored_bytes(const std::array<int, 3>& P, SpectrumStorage storage) {
  return static_cast<size_t>(StoredSpectrum::row_length(P[0])) * P[1] * P[2] *
         StoredSpectrum::element_bytes(storage);
}

Spectrum::Spectrum(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Spectrum::Spectrum(Spectrum&&) noexcept = default;
Spectrum& Spectrum::operator=(Spectrum&&) noexcept = default;
Spectrum::~Spectrum() = default;

const std::array<int, 3>& Spectrum::volume_dims() const { return impl_->dims; }
const std::array<int, 3>& Spectrum::padded_dims() const { return impl_->padded; }
const std::array<double, 3>& Spectrum::spacing() const { return impl_->spacing; }
double Spectrum::voxel_volume() const { return impl_->spacing[0] * impl_->spacing[1] * impl_->spacing[2]; }
const SpectrumOptions& Spectrum::options() const { return impl_->options; }
const StoredSpectrum& Spectrum::stored() const { return impl_->stored; }
double Spectrum::oversampling() const { return impl_->sigma; }
double Spectrum::storage_error() const { return impl_->storage_error; }

bool Spectrum::supports(const KernelSpec& kernel) const {
  try {
    check_kernel(kernel);
  } catch (const Error&) {
    return false;
  }
  return kernel.width <= StoredSpectrum::kMaxKernelWidth &&
         same_spatial_weight(resolve(kernel), impl_->options.kernel);
}

SliceKernel Spectrum::slice_kernel(const KernelSpec& kernel) const {
  std::optional<SliceKernel> k = try_slice_kernel(kernel);
  require(k.has_value(), "slice extraction: kernel " + kernel_name(kernel) +
                             " is not supported by a spectrum built for " + kernel_name(impl_->options.kernel) +
                             " (its spatial weight or width differs)");
  return *std::move(k);
}

std::optional<SliceKernel> Spectrum::try_slice_kernel(const KernelSpec& kernel) const {
  if (!supports(kernel)) return std::nullopt;
  return SliceKernel(*this, resolve(kernel));
}

KernelSpec Spectrum::resolve(KernelSpec kernel) const {
  if (kernel.oversampling <= 0) kernel.oversampling = impl_->sigma;
  return kernel;
}

size_t Spectrum::bytes_held() const { return impl_->stored.bytes_held(); }

cfloat Spectrum::at(int kx, int ky, int kz) const {
  const Impl& m = *impl_;
  const int px = m.padded[0], py = m.padded[1], pz = m.padded[2];
  kx = wrap(kx, px);
  ky = wrap(ky, py);
  kz = wrap(kz, pz);
  if (kx <= px / 2) return m.stored.decode(m.stored.element(kx, ky, kz));
  return std::conj(m.stored.decode(m.stored.element(px - kx, (py - ky) % py, (pz - kz) % pz)));
}

// Everything but the values: padded dims, sigma, the kernel resolved.
std::unique_ptr<Spectrum::Impl> Spectrum::describe(const std::array<int, 3>& dims, const std::array<double, 3>& spacing,
                                         const SpectrumOptions& options) {
  auto m = std::make_unique<Spectrum::Impl>();
  m->dims = dims;
  m->spacing = spacing;
  m->padded = padded_dims_for(dims, options.pad);
  check_memory(m->padded, options.storage);
  m->sigma = 1e300;
  for (int a = 0; a < 3; ++a) m->sigma = std::min(m->sigma, double(m->padded[a]) / m->dims[a]);
  m->options = options;
  m->options.progress = nullptr;  // only the build reports; the caller's callback need not outlive it
  if (m->options.kernel.oversampling <= 0) m->options.kernel.oversampling = m->sigma;
  return m;
}

Spectrum Spectrum::from_stored(const std::array<int, 3>& volume_dims, const std::array<double, 3>& spacing,
                               const SpectrumOptions& options, float scale, float offset,
                               std::shared_ptr<const void> owner, const void* values, size_t value_bytes,
                               double storage_error) {
  Volume shape;  // the checks of build(), on the dims and spacing alone
  shape.dims = volume_dims;
  shape.spacing = spacing;
  check_input(shape, options);
  require(std::isfinite(scale) && std::isfinite(offset) && scale > 0, "spectrum: bad storage scale or offset");
  auto m = describe(volume_dims, spacing, options);
  const auto& P = m->padded;
  const size_t row_len = StoredSpectrum::row_length(P[0]);
  const size_t want = row_len * P[1] * P[2] * StoredSpectrum::element_bytes(options.storage);
  require(value_bytes == want, "spectrum: " + std::to_string(value_bytes) + " value bytes, the padded size " +
                                   dims_text(P) + " needs " + std::to_string(want));
  require(std::isfinite(storage_error) && storage_error >= 0, "spectrum: bad storage error");
  m->stored = StoredSpectrum(P, options.storage, scale, offset, std::move(owner), values);
  m->storage_error = storage_error;
  return Spectrum(std::move(m));
}

Spectrum Spectrum::build(const Volume& volume, const SpectrumOptions& options, SpectrumBuildStats* stats) {
  check_input(volume, options);
  auto m = describe(volume.dims, volume.spacing, options);
  check_voxel_count(volume);

  const auto& P = m->padded;
  const int hw = P[0] / 2 + 1;
  const int L = StoredSpectrum::kGhostLeft;
  const int row = StoredSpectrum::row_length(P[0]);
  const size_t elements = static_cast<size_t>(row) * P[1] * P[2];
  const int threads = options.threads > 0 ? options.threads : default_thread_count();
  SpectrumBuildStats st;
  auto step = [&](const char* name) {
    if (options.progress) options.progress(name);
  };

  // Plan first: FftPlan plans on its own scratch array, freed before ours
  // exists. With a wisdom file the plan is read from it when it holds one
  // for this size and effort, and the file is rewritten after.
  step("plan");
  if (!options.fft_wisdom.empty()) init_fft(options.fft_wisdom);
  const FftPlan plan = FftPlan::r2c_3d_in_place_rows(P[2], P[1], P[0], row, L, options.effort, threads);
  if (!options.fft_wisdom.empty()) save_fft_wisdom();

  // Steps 1-3 into the FFT's array, which has the stored layout (rows of
  // `row` elements, x = 0 at element L: 2 row and 2 L floats).
  step("pad");
  auto t0 = Clock::now();
  HugeArray<float> grid(2 * elements);
  pad_centre_weight(volume, axis_weights(m->options.kernel, m->dims, P), P, 2 * static_cast<size_t>(row),
                    2 * static_cast<size_t>(L), grid.data(), threads);
  st.pad_ms = ms_since(t0);

  // Step 4: r2c in place on the padded rows, FFTW dims (Pz, Py, Px).
  step("fft");
  t0 = Clock::now();
  cfloat* out = reinterpret_cast<cfloat*>(grid.data()) + L;
  plan.execute_r2c(reinterpret_cast<float*>(out), out);
  st.fft_ms = ms_since(t0);

  // Step 5: float keeps the FFT's array (ghosts filled in place); two-byte
  // storage encodes it into its own, and the FFT's array goes.
  step("store");
  t0 = Clock::now();
  if (options.storage == SpectrumStorage::kFloat32) {
    m->stored = StoredSpectrum(P, std::move(grid));
  } else {
    const auto range = component_range(out, static_cast<size_t>(P[1]) * P[2], row, hw, threads);
    m->stored = StoredSpectrum(P, options.storage, range.first, range.second);
  }
  m->storage_error = store_with_ghosts(out, row, P, m->stored, threads);
  st.store_ms = ms_since(t0);
  if (stats) *stats = st;
  return Spectrum(std::move(m));
}

}  // namespace fwvr
