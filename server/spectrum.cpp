#include "server/spectrum.h"

#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>

#include "common/error.h"
#include "common/parallel.h"

namespace fwvr {
namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

int wrap(long long n, int p) {
  const long long r = n % p;
  return static_cast<int>(r < 0 ? r + p : r);
}

size_t physical_memory_bytes() {
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
  if (pages <= 0 || page <= 0) return static_cast<size_t>(1) << 40;
  return static_cast<size_t>(pages) * static_cast<size_t>(page);
}

// Sizes an array of n elements, asking for transparent huge pages before the
// first touch: on this project's VMs a first touch of fresh 4 KiB pages costs
// ~3 us (360 ms for the 131 MB input of a 256^3 volume), with huge pages 14 ms.
// The elements are value-initialised as by resize().
template <class T>
void allocate(AlignedVector<T>& v, size_t n) {
  v.clear();
  v.reserve(n);
  const size_t page = static_cast<size_t>(sysconf(_SC_PAGE_SIZE));
  const uintptr_t begin = (reinterpret_cast<uintptr_t>(v.data()) + page - 1) / page * page;
  const uintptr_t end = (reinterpret_cast<uintptr_t>(v.data()) + n * sizeof(T)) / page * page;
  if (end > begin + (static_cast<size_t>(2) << 20))
    madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);  // advice only: failure is fine
  v.resize(n);
}

size_t storage_element_bytes(SpectrumStorage s) {
  return s == SpectrumStorage::kFloat32 ? sizeof(cfloat) : 2 * sizeof(int16_t);
}

}  // namespace

SpectrumStorage parse_storage(const std::string& name) {
  if (name == "float" || name == "float32") return SpectrumStorage::kFloat32;
  if (name == "int16") return SpectrumStorage::kInt16;
  if (name == "half") return SpectrumStorage::kHalf;
  throw Error("unknown spectrum storage '" + name + "'; valid: float, int16, half");
}

std::string storage_name(SpectrumStorage storage) {
  switch (storage) {
    case SpectrumStorage::kFloat32: return "float";
    case SpectrumStorage::kInt16: return "int16";
    case SpectrumStorage::kHalf: return "half";
  }
  return "?";
}

std::vector<std::string> storage_names() { return {"float", "int16", "half"}; }

Spectrum::Spectrum(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Spectrum::Spectrum(Spectrum&&) noexcept = default;
Spectrum& Spectrum::operator=(Spectrum&&) noexcept = default;
Spectrum::~Spectrum() = default;

const std::array<int, 3>& Spectrum::volume_dims() const { return impl_->dims; }
const std::array<int, 3>& Spectrum::padded_dims() const { return impl_->padded; }
const std::array<double, 3>& Spectrum::spacing() const { return impl_->spacing; }
double Spectrum::voxel_volume() const { return impl_->spacing[0] * impl_->spacing[1] * impl_->spacing[2]; }
const SpectrumOptions& Spectrum::options() const { return impl_->options; }

bool Spectrum::supports(const KernelSpec& kernel) const {
  try {
    check_kernel(kernel);
  } catch (const Error&) {
    return false;
  }
  return kernel.width <= Impl::kMaxKernelWidth && same_spatial_weight(resolve(kernel), impl_->options.kernel);
}

double Spectrum::oversampling() const {
  double s = 1e300;
  for (int a = 0; a < 3; ++a) s = std::min(s, double(impl_->padded[a]) / impl_->dims[a]);
  return s;
}

KernelSpec Spectrum::resolve(KernelSpec kernel) const {
  if (kernel.oversampling <= 0) kernel.oversampling = oversampling();
  return kernel;
}

size_t Spectrum::bytes_held() const {
  const Impl& m = *impl_;
  return m.f32.size() * sizeof(cfloat) + m.i16.size() * sizeof(int16_t) +
         m.f16.size() * sizeof(Imath::half) + (m.y_offset.size() + m.z_offset.size()) * sizeof(int);
}

cfloat Spectrum::at(int kx, int ky, int kz) const {
  const Impl& m = *impl_;
  const int px = m.padded[0], py = m.padded[1], pz = m.padded[2];
  kx = wrap(kx, px);
  ky = wrap(ky, py);
  kz = wrap(kz, pz);
  if (kx <= px / 2) return m.decode(m.element(kx, ky, kz));
  return std::conj(m.decode(m.element(px - kx, (py - ky) % py, (pz - kz) % pz)));
}

Spectrum Spectrum::build(const Volume& volume, const SpectrumOptions& options, SpectrumBuildStats* stats) {
  require(std::isfinite(options.pad) && options.pad >= 0,
          "spectrum: pad must be a finite number >= 0, got " + std::to_string(options.pad));
  check_kernel(options.kernel);
  require(options.kernel.width <= Impl::kMaxKernelWidth, "spectrum: kernel wider than supported");
  const auto& N = volume.dims;
  require(N[0] > 0 && N[1] > 0 && N[2] > 0,
          "spectrum: volume '" + volume.name + "' is empty (" + std::to_string(N[0]) + " x " +
              std::to_string(N[1]) + " x " + std::to_string(N[2]) + ")");
  for (double s : volume.spacing)
    require(std::isfinite(s) && s > 0, "spectrum: voxel spacing must be finite and > 0");

  auto m = std::make_unique<Impl>();
  m->dims = N;
  m->spacing = volume.spacing;
  m->options = options;
  // P_i = next_fast_size(ceil((1 + pad) N_i)); the 1e-9 keeps 1.2 * 20 at 24
  // despite binary rounding of 1.2.
  constexpr double kMaxLength = 1 << 16;
  for (int a = 0; a < 3; ++a) {
    const double want = std::ceil((1 + options.pad) * N[a] - 1e-9);
    require(want <= kMaxLength, "spectrum: padded length " + std::to_string(want) + " along axis " +
                                    std::to_string(a) + " exceeds " + std::to_string(int(kMaxLength)));
    m->padded[a] = next_fast_size(static_cast<int>(want));
  }
  if (m->options.kernel.oversampling <= 0) {
    double sigma = 1e300;
    for (int a = 0; a < 3; ++a) sigma = std::min(sigma, double(m->padded[a]) / N[a]);
    m->options.kernel.oversampling = sigma;
  }
  const int px = m->padded[0], py = m->padded[1], pz = m->padded[2];
  constexpr int G = Impl::kGhost;
  m->row_len = px / 2 + 1 + 2 * G;

  // Size checks before any allocation: element indices are int (the gather's
  // offset tables), and the peak (real input + complex output, then complex
  // output + stored copy) must fit in 3/4 of physical memory.
  const size_t real_count = static_cast<size_t>(px) * py * pz;
  const size_t complex_count = static_cast<size_t>(px / 2 + 1) * py * pz;
  const size_t stored_count = static_cast<size_t>(m->row_len) * py * pz;
  require(stored_count < static_cast<size_t>(std::numeric_limits<int>::max()),
          "spectrum: padded size " + std::to_string(px) + " x " + std::to_string(py) + " x " +
              std::to_string(pz) + " has too many elements for 32-bit offsets");
  const size_t peak = std::max(real_count * sizeof(float) + complex_count * sizeof(cfloat),
                               complex_count * sizeof(cfloat) +
                                   stored_count * storage_element_bytes(options.storage));
  const size_t limit = physical_memory_bytes() / 4 * 3;
  require(peak <= limit, "spectrum: padded size " + std::to_string(px) + " x " + std::to_string(py) +
                             " x " + std::to_string(pz) + " needs " + std::to_string(peak >> 20) +
                             " MiB, over the limit of " + std::to_string(limit >> 20) + " MiB");

  require(volume.data.size() == volume.voxel_count(),
          "spectrum: volume '" + volume.name + "' holds " + std::to_string(volume.data.size()) +
              " values, its dimensions need " + std::to_string(volume.voxel_count()));

  const int threads = options.threads > 0 ? options.threads : default_thread_count();
  SpectrumBuildStats st;

  // Plan first: FftPlan plans on its own scratch arrays, freed before ours exist.
  const FftPlan plan = FftPlan::r2c_3d(pz, py, px, options.effort, threads);

  // 1-2. Pad and centre: voxel (i, j, k) -> ((i - Nx/2) mod Px, ...).
  auto t0 = Clock::now();
  AlignedVector<float> real;
  allocate(real, real_count);  // zero-filled
  AlignedVector<cfloat> out;   // the r2c output, touched here so fft_ms is the transform alone
  allocate(out, complex_count);
  const int hx = N[0] / 2;
  parallel_for(0, N[2], [&](int lo, int hi) {
    for (int k = lo; k < hi; ++k)
      for (int j = 0; j < N[1]; ++j) {
        float* row = real.data() + (static_cast<size_t>(wrap(k - N[2] / 2, pz)) * py +
                                    wrap(j - N[1] / 2, py)) * px;
        const float* src = volume.data.data() + volume.index(0, j, k);
        // i in [0, hx) -> px - hx + i; i in [hx, Nx) -> i - hx.
        std::memcpy(row + px - hx, src, sizeof(float) * hx);
        std::memcpy(row, src + hx, sizeof(float) * (N[0] - hx));
      }
  }, threads);
  st.pad_ms = ms_since(t0);

  // 3. Spatial weight w(x) w(y) w(z), t = (centred index) / P, over the volume's support.
  t0 = Clock::now();
  const KernelSpec plain{KernelType::kTricubic, 4, false};
  if (!same_spatial_weight(m->options.kernel, plain)) {
    std::array<std::vector<float>, 3> w;
    for (int a = 0; a < 3; ++a) {
      w[a].resize(m->padded[a]);
      for (int x = 0; x < m->padded[a]; ++x) {
        const int c = x <= m->padded[a] / 2 ? x : x - m->padded[a];  // signed centred index
        const bool inside = c >= -(N[a] / 2) && c < N[a] - N[a] / 2;
        w[a][x] = inside ? static_cast<float>(spatial_weight(m->options.kernel, double(c) / m->padded[a])) : 0.f;
      }
    }
    parallel_for(0, pz, [&](int lo, int hi) {
      for (int z = lo; z < hi; ++z) {
        if (w[2][z] == 0.f) continue;
        for (int y = 0; y < py; ++y) {
          const float wyz = w[1][y] * w[2][z];
          if (wyz == 0.f) continue;
          float* row = real.data() + (static_cast<size_t>(z) * py + y) * px;
          for (int x = 0; x < px; ++x) row[x] *= wyz * w[0][x];
        }
      }
    }, threads);
  }
  st.weight_ms = ms_since(t0);

  // 4. r2c, FFTW dims (Pz, Py, Px).
  t0 = Clock::now();
  plan.execute_r2c(real.data(), out.data());
  st.fft_ms = ms_since(t0);
  AlignedVector<float>().swap(real);

  // 5. Store with ghost columns; y/z wrap tables.
  t0 = Clock::now();
  const int hw = px / 2 + 1;
  auto full = [&](int kx, int ky, int kz) -> cfloat {  // F at any index, from the r2c half
    kx = wrap(kx, px);
    ky = wrap(ky, py);
    kz = wrap(kz, pz);
    if (kx <= px / 2) return out[(static_cast<size_t>(kz) * py + ky) * hw + kx];
    return std::conj(out[(static_cast<size_t>((pz - kz) % pz) * py + (py - ky) % py) * hw + (px - kx)]);
  };
  m->y_offset.resize(py + 2 * G + 1);
  m->z_offset.resize(pz + 2 * G + 1);
  for (int n = -G; n <= py + G; ++n) m->y_offset[n + G] = wrap(n, py) * m->row_len;
  for (int n = -G; n <= pz + G; ++n) m->z_offset[n + G] = wrap(n, pz) * py * m->row_len;

  // Component range for the global maps (ghost columns hold conjugates: -im too).
  float lo_c = std::numeric_limits<float>::max(), hi_c = -lo_c;
  if (options.storage != SpectrumStorage::kFloat32) {
    std::mutex mu;
    parallel_for(0, pz, [&](int lo, int hi) {
      float l = std::numeric_limits<float>::max(), h = -l;
      for (size_t e = static_cast<size_t>(lo) * py * hw; e < static_cast<size_t>(hi) * py * hw; ++e) {
        const float re = out[e].real(), im = std::abs(out[e].imag());
        l = std::min({l, re, -im});
        h = std::max({h, re, im});
      }
      std::lock_guard<std::mutex> lock(mu);
      lo_c = std::min(lo_c, l);
      hi_c = std::max(hi_c, h);
    }, threads);
  }
  switch (options.storage) {
    case SpectrumStorage::kFloat32: allocate(m->f32, stored_count); break;
    case SpectrumStorage::kInt16: {
      // Map [lo_c, hi_c] onto [-32768, 32767]: c = q scale + offset, with the
      // offset snapped to a whole number of steps (offset = k scale) so that
      // c = 0 decodes to exactly 0. Without the snap every component far
      // below one step (most of a padded volume's high frequencies) rounds
      // to the same q and decodes to the same nonzero value, up to scale / 2:
      // a constant added to the whole spectrum, i.e. a spike at the image's
      // origin (measured: 2.4 % of the image's range at the centre pixel of a
      // kb6 128^3 phantom view, against 0.6 % elsewhere). The snap moves the
      // map by less than a step, so the range gets one step of room:
      // step = range / 65534, k = floor(lo / step + 32768) puts lo at
      // q in [-32768, -32767) and hi = lo + 65534 step at q in (32766, 32767].
      // offset is formed in float as k * scale, so 0 decodes as
      // (-k) scale + k scale = 0 (to one rounding if the decode fuses).
      const double range = std::max(static_cast<double>(hi_c) - lo_c, 1e-30);
      m->scale = static_cast<float>(range / 65534.0);
      const double k = std::floor(lo_c / static_cast<double>(m->scale) + 32768.0);
      m->offset = static_cast<float>(k) * m->scale;
      allocate(m->i16, 2 * stored_count);
      break;
    }
    case SpectrumStorage::kHalf: {
      // |c| / scale <= 2^15 < 65504 (half's largest); normals reach 2^-14,
      // so components down to 2^-29 of the maximum keep full relative precision.
      const double amax = std::max({std::abs(static_cast<double>(lo_c)), static_cast<double>(hi_c), 1e-30});
      m->scale = static_cast<float>(amax / 32768.0);
      allocate(m->f16, 2 * stored_count);
      break;
    }
  }
  const double inv_scale = 1.0 / m->scale;
  auto put = [&](size_t e, cfloat c) {
    switch (options.storage) {
      case SpectrumStorage::kFloat32: m->f32[e] = c; break;
      case SpectrumStorage::kInt16: {
        auto q = [&](float x) {
          const double v = std::nearbyint((x - static_cast<double>(m->offset)) * inv_scale);
          return static_cast<int16_t>(std::clamp(v, -32768.0, 32767.0));
        };
        m->i16[2 * e] = q(c.real());
        m->i16[2 * e + 1] = q(c.imag());
        break;
      }
      case SpectrumStorage::kHalf:
        m->f16[2 * e] = Imath::half(static_cast<float>(c.real() * inv_scale));
        m->f16[2 * e + 1] = Imath::half(static_cast<float>(c.imag() * inv_scale));
        break;
    }
  };
  Impl& mi = *m;
  parallel_for(0, pz, [&](int lo, int hi) {
    for (int kz = lo; kz < hi; ++kz)
      for (int ky = 0; ky < py; ++ky) {
        const size_t row = mi.element(0, ky, kz);
        const cfloat* src = out.data() + (static_cast<size_t>(kz) * py + ky) * hw;
        for (int kx = 0; kx < hw; ++kx) put(row + kx, src[kx]);
        for (int g = 1; g <= G; ++g) {
          put(row - g, full(-g, ky, kz));
          put(row + px / 2 + g, full(px / 2 + g, ky, kz));
        }
      }
  }, threads);
  st.store_ms = ms_since(t0);
  if (stats) *stats = st;
  return Spectrum(std::move(m));
}

}  // namespace fwvr
