#include "server/spectrum_storage.h"

#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstring>
#include <new>

#include <Imath/half.h>

#include "common/error.h"

namespace fwvr {
namespace {

int wrap(long long n, int p) {
  const long long r = n % p;
  return static_cast<int>(r < 0 ? r + p : r);
}

}  // namespace

template <class T>
HugeArray<T>::HugeArray(size_t n) : size_(n) {
  if (n == 0) return;
  if (n > static_cast<size_t>(-1) / sizeof(T)) throw std::bad_array_new_length();
  data_.reset(static_cast<T*>(fftwf_malloc(n * sizeof(T))));
  if (!data_) throw std::bad_alloc();
  const size_t page = static_cast<size_t>(sysconf(_SC_PAGE_SIZE));
  const uintptr_t begin = (reinterpret_cast<uintptr_t>(data_.get()) + page - 1) / page * page;
  const uintptr_t end = (reinterpret_cast<uintptr_t>(data_.get()) + n * sizeof(T)) / page * page;
  if (end > begin + (static_cast<size_t>(2) << 20))
    madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);  // advice only: failure is fine
}

template <class T>
void HugeArray<T>::Free::operator()(T* p) const {
  fftwf_free(p);
}

template class HugeArray<float>;
template class HugeArray<int16_t>;
template class HugeArray<uint16_t>;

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

size_t StoredSpectrum::element_bytes(SpectrumStorage s) {
  return s == SpectrumStorage::kFloat32 ? sizeof(cfloat) : 2 * sizeof(int16_t);
}

void StoredSpectrum::set_layout(const std::array<int, 3>& padded) {
  const int px = padded[0], py = padded[1], pz = padded[2];
  constexpr int G = kGhost;
  row_len_ = px / 2 + 1 + 2 * G;
  y_offset_.resize(py + 2 * G + 1);
  z_offset_.resize(pz + 2 * G + 1);
  for (int n = -G; n <= py + G; ++n) y_offset_[n + G] = wrap(n, py) * row_len_;
  for (int n = -G; n <= pz + G; ++n) z_offset_[n + G] = wrap(n, pz) * py * row_len_;
  count_ = static_cast<size_t>(row_len_) * py * pz;
}

size_t StoredSpectrum::value_bytes() const { return count_ * element_bytes(storage_); }

StoredSpectrum::StoredSpectrum(const std::array<int, 3>& padded, SpectrumStorage storage, float scale, float offset,
                               std::shared_ptr<const void> owner, const void* values)
    : storage_(storage), values_(values), owner_(std::move(owner)), scale_(scale), offset_(offset) {
  assert(owner_ && values_);
  set_layout(padded);
  inv_scale_ = 1.0 / scale_;
}

StoredSpectrum::StoredSpectrum(const std::array<int, 3>& padded, SpectrumStorage storage, float lo, float hi)
    : storage_(storage) {
  set_layout(padded);
  const size_t count = count_;
  switch (storage) {
    case SpectrumStorage::kFloat32: f32_ = HugeArray<float>(2 * count); break;
    case SpectrumStorage::kInt16: {
      // Map [lo, hi] onto [-32768, 32767]: c = q scale + offset, with the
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
      const double range = std::max(static_cast<double>(hi) - lo, 1e-30);
      scale_ = static_cast<float>(range / 65534.0);
      const double k = std::floor(lo / static_cast<double>(scale_) + 32768.0);
      offset_ = static_cast<float>(k) * scale_;
      i16_ = HugeArray<int16_t>(2 * count);
      break;
    }
    case SpectrumStorage::kHalf: {
      // |c| / scale <= 2^15 < 65504 (half's largest); normals reach 2^-14,
      // so components down to 2^-29 of the maximum keep full relative precision.
      const double amax = std::max({std::abs(static_cast<double>(lo)), static_cast<double>(hi), 1e-30});
      scale_ = static_cast<float>(amax / 32768.0);
      f16_ = HugeArray<uint16_t>(2 * count);
      break;
    }
  }
  inv_scale_ = 1.0 / scale_;
  values_ = storage == SpectrumStorage::kFloat32 ? static_cast<const void*>(f32_.data())
            : storage == SpectrumStorage::kInt16 ? static_cast<const void*>(i16_.data())
                                                 : static_cast<const void*>(f16_.data());
}

size_t StoredSpectrum::bytes_held() const { return value_bytes() + (y_offset_.size() + z_offset_.size()) * sizeof(int); }

void StoredSpectrum::encode(size_t e, cfloat c) {
  assert(!owner_);
  switch (storage_) {
    case SpectrumStorage::kFloat32:
      f32_[2 * e] = c.real();
      f32_[2 * e + 1] = c.imag();
      return;
    case SpectrumStorage::kInt16: {
      auto q = [&](float x) {
        const double v = std::nearbyint((x - static_cast<double>(offset_)) * inv_scale_);
        return static_cast<int16_t>(std::clamp(v, -32768.0, 32767.0));
      };
      i16_[2 * e] = q(c.real());
      i16_[2 * e + 1] = q(c.imag());
      return;
    }
    case SpectrumStorage::kHalf:
      f16_[2 * e] = Imath::half(static_cast<float>(c.real() * inv_scale_)).bits();
      f16_[2 * e + 1] = Imath::half(static_cast<float>(c.imag() * inv_scale_)).bits();
      return;
  }
}

cfloat StoredSpectrum::decode(size_t e) const {
  switch (storage_) {
    case SpectrumStorage::kFloat32: {
      const float* f = static_cast<const float*>(values_);
      return {f[2 * e], f[2 * e + 1]};
    }
    case SpectrumStorage::kInt16: {
      const int16_t* q = static_cast<const int16_t*>(values_);
      return {q[2 * e] * scale_ + offset_, q[2 * e + 1] * scale_ + offset_};
    }
    case SpectrumStorage::kHalf: {
      const uint16_t* h = static_cast<const uint16_t*>(values_);
      Imath::half re, im;
      re.setBits(h[2 * e]);
      im.setBits(h[2 * e + 1]);
      return {static_cast<float>(re) * scale_, static_cast<float>(im) * scale_};
    }
  }
  return {};
}

RawView StoredSpectrum::raw() const {
  RawView r;
  r.storage = storage_;
  r.data = values_;
  r.y_offset = y_offset_.data() + kGhost;
  r.z_offset = z_offset_.data() + kGhost;
  if (storage_ != SpectrumStorage::kFloat32) {
    r.scale = scale_;
    r.offset = offset_;
  }
  return r;
}

}  // namespace fwvr
