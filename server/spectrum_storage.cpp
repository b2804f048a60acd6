#include "server/spectrum_storage.h"

#include <cpuid.h>
#include <immintrin.h>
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
HugeArray<T>::HugeArray(size_t n, HugeFill fill) : size_(n) {
  if (n == 0) return;
  if (n > static_cast<size_t>(-1) / sizeof(T)) throw std::bad_array_new_length();
  const size_t bytes = n * sizeof(T);
  constexpr size_t kHuge = static_cast<size_t>(2) << 20;
  if (fill == HugeFill::kZero && bytes >= 2 * kHuge) {
    // A mapping of whole 2 MiB pages on a 2 MiB boundary: every page can be
    // huge, and all are zero until written.
    const size_t mapped = (bytes + kHuge - 1) / kHuge * kHuge;
    void* raw = mmap(nullptr, mapped + kHuge, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (raw == MAP_FAILED) throw std::bad_alloc();
    const uintptr_t begin = (reinterpret_cast<uintptr_t>(raw) + kHuge - 1) / kHuge * kHuge;
    const size_t head = begin - reinterpret_cast<uintptr_t>(raw);
    if (head) munmap(raw, head);
    if (kHuge - head) munmap(reinterpret_cast<void*>(begin + mapped), kHuge - head);
    madvise(reinterpret_cast<void*>(begin), mapped, MADV_HUGEPAGE);  // advice only: failure is fine
    data_ = std::unique_ptr<T, Free>(reinterpret_cast<T*>(begin), Free{mapped});
    return;
  }
  data_.reset(static_cast<T*>(fftwf_malloc(bytes)));
  if (!data_) throw std::bad_alloc();
  if (fill == HugeFill::kZero) {
    std::memset(static_cast<void*>(data_.get()), 0, bytes);
    return;
  }
  const size_t page = static_cast<size_t>(sysconf(_SC_PAGE_SIZE));
  const uintptr_t begin = (reinterpret_cast<uintptr_t>(data_.get()) + page - 1) / page * page;
  const uintptr_t end = (reinterpret_cast<uintptr_t>(data_.get()) + bytes) / page * page;
  if (end > begin + kHuge) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);  // advice only
}

template <class T>
void HugeArray<T>::Free::operator()(T* p) const {
  if (mapped_bytes) munmap(p, mapped_bytes);
  else fftwf_free(p);
}

template <class T>
template <class U>
HugeArray<U> HugeArray<T>::reuse_as(size_t n) && {
  assert(n * sizeof(U) <= size_ * sizeof(T));
  HugeArray<U> out;
  const size_t mapped = data_.get_deleter().mapped_bytes;
  out.data_ = std::unique_ptr<U, typename HugeArray<U>::Free>(reinterpret_cast<U*>(data_.release()),
                                                              typename HugeArray<U>::Free{mapped});
  out.size_ = n;
  size_ = 0;
  return out;
}

template <class T>
void HugeArray<T>::trim() {
  constexpr size_t kHuge = static_cast<size_t>(2) << 20;
  size_t& mapped = data_.get_deleter().mapped_bytes;
  const size_t keep = (size_ * sizeof(T) + kHuge - 1) / kHuge * kHuge;
  if (keep == 0 || mapped <= keep) return;  // fftwf_malloc's (mapped 0), or no whole page above size()
  if (munmap(reinterpret_cast<char*>(data_.get()) + keep, mapped - keep) == 0) mapped = keep;
}

void touch_pages(void* p, size_t bytes) {
  constexpr uintptr_t kPage = 4096;
  if (bytes == 0) return;
  char* c = static_cast<char*>(p);
  *c = 0;
  const uintptr_t a = reinterpret_cast<uintptr_t>(c);
  for (uintptr_t q = (a + kPage) / kPage * kPage; q < a + bytes; q += kPage) *reinterpret_cast<char*>(q) = 0;
}

template class HugeArray<float>;
template class HugeArray<int16_t>;
template class HugeArray<uint16_t>;
template HugeArray<int16_t> HugeArray<float>::reuse_as<int16_t>(size_t) &&;
template HugeArray<uint16_t> HugeArray<float>::reuse_as<uint16_t>(size_t) &&;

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
  row_len_ = row_length(px);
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

StoredSpectrum::StoredSpectrum(const std::array<int, 3>& padded, HugeArray<float>&& values)
    : storage_(SpectrumStorage::kFloat32), f32_(std::move(values)) {
  set_layout(padded);
  require(f32_.size() == 2 * count_, "stored spectrum: float array of the wrong size for the layout");
  values_ = f32_.data();
}

StoredSpectrum::StoredSpectrum(const std::array<int, 3>& padded, SpectrumStorage storage, float lo, float hi)
    : storage_(storage) {
  set_layout(padded);
  set_map(lo, hi);
  switch (storage) {
    case SpectrumStorage::kFloat32: f32_ = HugeArray<float>(2 * count_); break;
    case SpectrumStorage::kInt16: i16_ = HugeArray<int16_t>(2 * count_); break;
    case SpectrumStorage::kHalf: f16_ = HugeArray<uint16_t>(2 * count_); break;
  }
  point_values();
}

StoredSpectrum::StoredSpectrum(const std::array<int, 3>& padded, SpectrumStorage storage, float lo, float hi,
                               HugeArray<float>&& values)
    : storage_(storage) {
  require(storage != SpectrumStorage::kFloat32, "stored spectrum: in-place encoding is for two-byte storage");
  set_layout(padded);
  require(values.size() == 2 * count_, "stored spectrum: float array of the wrong size for the layout");
  set_map(lo, hi);
  if (storage == SpectrumStorage::kInt16) i16_ = std::move(values).reuse_as<int16_t>(2 * count_);
  else f16_ = std::move(values).reuse_as<uint16_t>(2 * count_);
  point_values();
}

void StoredSpectrum::release_float_tail() {
  i16_.trim();
  f16_.trim();
}

void StoredSpectrum::point_values() {
  values_ = storage_ == SpectrumStorage::kFloat32 ? static_cast<const void*>(f32_.data())
            : storage_ == SpectrumStorage::kInt16 ? static_cast<const void*>(i16_.data())
                                                  : static_cast<const void*>(f16_.data());
}

void StoredSpectrum::set_map(float lo, float hi) {
  switch (storage_) {
    case SpectrumStorage::kFloat32: break;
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
      break;
    }
    case SpectrumStorage::kHalf: {
      // |c| / scale <= 2^15 < 65504 (half's largest); normals reach 2^-14,
      // so components down to 2^-29 of the maximum keep full relative precision.
      const double amax = std::max({std::abs(static_cast<double>(lo)), static_cast<double>(hi), 1e-30});
      scale_ = static_cast<float>(amax / 32768.0);
      break;
    }
  }
  inv_scale_ = 1.0 / scale_;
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

namespace {

// One component to int16 and back, as encode() and decode() do it:
// q = clamp(round((x - offset) / scale)), decoded q scale + offset in float.
inline double encode_int16(float x, double offset, double inv_scale, float scale, float offset_f, int16_t& q) {
  const double v = std::clamp(std::nearbyint((x - offset) * inv_scale), -32768.0, 32767.0);
  q = static_cast<int16_t>(v);
  const double err = static_cast<double>(static_cast<float>(v) * scale + offset_f) - x;
  return err * err;
}

inline double encode_half(float x, double inv_scale, float scale, uint16_t& h) {
  const Imath::half v(static_cast<float>(x * inv_scale));
  h = v.bits();
  const double err = static_cast<double>(static_cast<float>(v) * scale) - x;
  return err * err;
}

bool cpu_has_f16c() {
  static const bool has = [] {
    unsigned a = 0, b = 0, c = 0, d = 0;
    return __get_cpuid(1, &a, &b, &c, &d) && (c & bit_F16C) && (c & bit_AVX);
  }();
  return has;
}

// The two AVX encode loops below share these: 8 floats widened to double
// (lanes 0-3, 4-7), the squared error of their decoded values added in
// double, and the lanes' sum in a fixed order.
[[gnu::target("avx")]] inline void widen8(const float* x, __m256d& lo, __m256d& hi) {
  const __m256 xf = _mm256_loadu_ps(x);
  lo = _mm256_cvtps_pd(_mm256_castps256_ps128(xf));
  hi = _mm256_cvtps_pd(_mm256_extractf128_ps(xf, 1));
}
[[gnu::target("avx")]] inline __m256d add_squared_error(__m256d acc, __m256 decoded, __m256d lo, __m256d hi) {
  const __m256d elo = _mm256_sub_pd(_mm256_cvtps_pd(_mm256_castps256_ps128(decoded)), lo);
  const __m256d ehi = _mm256_sub_pd(_mm256_cvtps_pd(_mm256_extractf128_ps(decoded, 1)), hi);
  return _mm256_add_pd(acc, _mm256_add_pd(_mm256_mul_pd(elo, elo), _mm256_mul_pd(ehi, ehi)));
}
[[gnu::target("avx")]] inline double lane_sum(__m256d acc) {
  alignas(32) double a[4];
  _mm256_store_pd(a, acc);
  return (a[0] + a[1]) + (a[2] + a[3]);
}

// encode_half over n components, 8 at a time by F16C (vcvtps2ph with
// round-to-nearest-even, what Imath's half(float) does).
[[gnu::target("avx,f16c")]] double encode_half_f16c(const float* x, size_t n, double inv_scale, float scale,
                                                      uint16_t* h) {
  const __m256d inv = _mm256_set1_pd(inv_scale);
  const __m256 sc = _mm256_set1_ps(scale);
  __m256d acc = _mm256_setzero_pd();
  size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    __m256d lo, hi;
    widen8(x + i, lo, hi);
    const __m256 f = _mm256_set_m128(_mm256_cvtpd_ps(_mm256_mul_pd(hi, inv)), _mm256_cvtpd_ps(_mm256_mul_pd(lo, inv)));
    const __m128i bits = _mm256_cvtps_ph(f, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(h + i), bits);
    acc = add_squared_error(acc, _mm256_mul_ps(_mm256_cvtph_ps(bits), sc), lo, hi);
  }
  double lost = lane_sum(acc);
  for (; i < n; ++i) lost += encode_half(x[i], inv_scale, scale, h[i]);
  return lost;
}

bool cpu_has_avx2() {
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
}

// clamp(round_to_nearest_even((d - off) inv), qlo, qhi), 4 lanes.
[[gnu::target("avx2")]] inline __m256d quantise_int16(__m256d d, __m256d off, __m256d inv, __m256d qlo, __m256d qhi) {
  const __m256d r = _mm256_round_pd(_mm256_mul_pd(_mm256_sub_pd(d, off), inv),
                                    _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  return _mm256_min_pd(_mm256_max_pd(r, qlo), qhi);
}

// encode_int16 over n components, 8 at a time by AVX2 in double, as the
// scalar code computes it: (x - offset) inv_scale rounded to nearest even
// (nearbyint in the default rounding mode), clamped, the decoded value
// v scale + offset_f in float (no FMA in this target: two roundings, as
// the scalar build at x86-64-v2).
[[gnu::target("avx2")]] double encode_int16_avx2(const float* x, size_t n, double offset, double inv_scale,
                                                   float scale, float offset_f, int16_t* q) {
  const __m256d off = _mm256_set1_pd(offset), inv = _mm256_set1_pd(inv_scale);
  const __m256d qlo = _mm256_set1_pd(-32768.0), qhi = _mm256_set1_pd(32767.0);
  const __m256 sc = _mm256_set1_ps(scale), of = _mm256_set1_ps(offset_f);
  __m256d acc = _mm256_setzero_pd();
  size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    __m256d lo, hi;
    widen8(x + i, lo, hi);
    const __m256d vlo = quantise_int16(lo, off, inv, qlo, qhi), vhi = quantise_int16(hi, off, inv, qlo, qhi);
    const __m128i packed = _mm_packs_epi32(_mm256_cvtpd_epi32(vlo), _mm256_cvtpd_epi32(vhi));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(q + i), packed);
    const __m256 d = _mm256_add_ps(_mm256_mul_ps(_mm256_set_m128(_mm256_cvtpd_ps(vhi), _mm256_cvtpd_ps(vlo)), sc), of);
    acc = add_squared_error(acc, d, lo, hi);
  }
  double lost = lane_sum(acc);
  for (; i < n; ++i) lost += encode_int16(x[i], offset, inv_scale, scale, offset_f, q[i]);
  return lost;
}

bool cpu_has_avx512() {
  static const bool has = __builtin_cpu_supports("avx512f") && cpu_has_f16c();
  return has;
}

// The AVX-512 loops: 16 components a step, the same double arithmetic as
// the AVX2 / F16C loops (and the scalar code), every rounding explicit
// (the _round_ forms, round to nearest, are never fused into an FMA), then
// the narrower loop for the last 0-15 components. 16 floats as two
// halves of 8 doubles; two halves of 8 floats joined into one register.
constexpr int kNearest = _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC;
// GCC 12's avx512fintrin.h initialises its "undefined" pass-through
// operands from themselves, which -Wmaybe-uninitialized reports at -O3.
#pragma GCC diagnostic push
#if !defined(__clang__)  // a GCC-only warning group (clang, the sanitizer build, has no such warning)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

[[gnu::target("avx512f,f16c")]] inline __m512 join8(__m256 lo, __m256 hi) {
  return _mm512_castpd_ps(_mm512_insertf64x4(_mm512_castps_pd(_mm512_castps256_ps512(lo)), _mm256_castps_pd(hi), 1));
}

[[gnu::target("avx512f,f16c")]] inline __m512d add_squared_error512(__m512d acc, __m512 decoded, __m512d lo,
                                                                     __m512d hi) {
  const __m256 dlo = _mm512_castps512_ps256(decoded);
  const __m256 dhi = _mm256_castpd_ps(_mm512_extractf64x4_pd(_mm512_castps_pd(decoded), 1));
  const __m512d elo = _mm512_sub_round_pd(_mm512_cvtps_pd(dlo), lo, kNearest);
  const __m512d ehi = _mm512_sub_round_pd(_mm512_cvtps_pd(dhi), hi, kNearest);
  return _mm512_add_round_pd(acc, _mm512_add_round_pd(_mm512_mul_round_pd(elo, elo, kNearest),
                                                      _mm512_mul_round_pd(ehi, ehi, kNearest), kNearest),
                             kNearest);
}

[[gnu::target("avx512f,f16c")]] double encode_half_avx512(const float* x, size_t n, double inv_scale, float scale,
                                                          uint16_t* h) {
  const __m512d inv = _mm512_set1_pd(inv_scale);
  const __m512 sc = _mm512_set1_ps(scale);
  __m512d acc = _mm512_setzero_pd();
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m512d lo = _mm512_cvtps_pd(_mm256_loadu_ps(x + i)), hi = _mm512_cvtps_pd(_mm256_loadu_ps(x + i + 8));
    const __m256 flo = _mm512_cvtpd_ps(_mm512_mul_round_pd(lo, inv, kNearest));
    const __m256 fhi = _mm512_cvtpd_ps(_mm512_mul_round_pd(hi, inv, kNearest));
    const __m128i blo = _mm256_cvtps_ph(flo, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    const __m128i bhi = _mm256_cvtps_ph(fhi, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(h + i), blo);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(h + i + 8), bhi);
    const __m512 decoded = _mm512_mul_round_ps(join8(_mm256_cvtph_ps(blo), _mm256_cvtph_ps(bhi)), sc, kNearest);
    acc = add_squared_error512(acc, decoded, lo, hi);
  }
  alignas(64) double a[8];
  _mm512_store_pd(a, acc);
  const double lost = ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
  return lost + encode_half_f16c(x + i, n - i, inv_scale, scale, h + i);
}

// clamp(round_to_nearest_even((d - off) inv), qlo, qhi), 8 lanes.
[[gnu::target("avx512f,f16c")]] inline __m512d quantise_int16_512(__m512d d, __m512d off, __m512d inv, __m512d qlo,
                                                                  __m512d qhi) {
  const __m512d t = _mm512_mul_round_pd(_mm512_sub_round_pd(d, off, kNearest), inv, kNearest);
  return _mm512_min_pd(_mm512_max_pd(_mm512_roundscale_pd(t, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC), qlo), qhi);
}

[[gnu::target("avx512f,f16c")]] double encode_int16_avx512(const float* x, size_t n, double offset, double inv_scale,
                                                           float scale, float offset_f, int16_t* q) {
  const __m512d off = _mm512_set1_pd(offset), inv = _mm512_set1_pd(inv_scale);
  const __m512d qlo = _mm512_set1_pd(-32768.0), qhi = _mm512_set1_pd(32767.0);
  const __m512 sc = _mm512_set1_ps(scale), of = _mm512_set1_ps(offset_f);
  __m512d acc = _mm512_setzero_pd();
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m512d lo = _mm512_cvtps_pd(_mm256_loadu_ps(x + i)), hi = _mm512_cvtps_pd(_mm256_loadu_ps(x + i + 8));
    const __m512d vlo = quantise_int16_512(lo, off, inv, qlo, qhi), vhi = quantise_int16_512(hi, off, inv, qlo, qhi);
    const __m512i v32 = _mm512_inserti64x4(_mm512_castsi256_si512(_mm512_cvtpd_epi32(vlo)), _mm512_cvtpd_epi32(vhi), 1);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(q + i), _mm512_cvtepi32_epi16(v32));  // in range: no saturation needed
    const __m512 v = join8(_mm512_cvtpd_ps(vlo), _mm512_cvtpd_ps(vhi));
    const __m512 decoded = _mm512_add_round_ps(_mm512_mul_round_ps(v, sc, kNearest), of, kNearest);
    acc = add_squared_error512(acc, decoded, lo, hi);
  }
  alignas(64) double a[8];
  _mm512_store_pd(a, acc);
  const double lost = ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
  return lost + encode_int16_avx2(x + i, n - i, offset, inv_scale, scale, offset_f, q + i);
}
#pragma GCC diagnostic pop

}  // namespace

double StoredSpectrum::encode_row(size_t e, const cfloat* src, int n) {
  assert(!owner_);
  const float* x = reinterpret_cast<const float*>(src);
  const size_t count = 2 * static_cast<size_t>(n);
  double lost = 0;
  switch (storage_) {
    case SpectrumStorage::kFloat32:
      std::memcpy(f32_.data() + 2 * e, x, count * sizeof(float));
      return 0;
    case SpectrumStorage::kInt16: {
      int16_t* q = i16_.data() + 2 * e;
      if (cpu_has_avx512())
        return encode_int16_avx512(x, count, static_cast<double>(offset_), inv_scale_, scale_, offset_, q);
      if (cpu_has_avx2())
        return encode_int16_avx2(x, count, static_cast<double>(offset_), inv_scale_, scale_, offset_, q);
      for (size_t i = 0; i < count; ++i)
        lost += encode_int16(x[i], static_cast<double>(offset_), inv_scale_, scale_, offset_, q[i]);
      return lost;
    }
    case SpectrumStorage::kHalf: {
      uint16_t* h = f16_.data() + 2 * e;
      if (cpu_has_avx512()) return encode_half_avx512(x, count, inv_scale_, scale_, h);
      if (cpu_has_f16c()) return encode_half_f16c(x, count, inv_scale_, scale_, h);
      for (size_t i = 0; i < count; ++i) lost += encode_half(x[i], inv_scale_, scale_, h[i]);
      return lost;
    }
  }
  return 0;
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
