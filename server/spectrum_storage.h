#pragma once
// StoredSpectrum: the layout in which a Spectrum keeps its values and the one
// owner of their encodings (float32, int16, half).
//
// Layout. Rows (kz, ky), kz in [0, P_z), ky in [0, P_y), each of row_len
// elements (row_length(P_x)): L = kGhostLeft ghost columns for kx < 0, the
// P_x/2 + 1 columns kx in [0, P_x/2], then at least G ghost columns, the
// row rounded up to a multiple of 4 elements. Ghosts are filled by the
// builder from Hermitian symmetry and periodicity, so a tap window of width
// W <= kMaxKernelWidth around any kx in [0, P_x/2] needs no test, and a read
// of up to 8 elements from its first tap stays inside the row. ky and kz
// wrap through tables: the element of (kx, ky, kz), -G <= ky < P_y + G
// (same for kz), is
//   z_offset[kz + G] + y_offset[ky + G] + (kx + L).
// L = 8 and rows of 4k elements put kx = 0 of every row on a 32-byte
// boundary (for float: 64 and 32k bytes from the array's start): the layout
// of FFTW's in-place r2c with padded rows, so a float spectrum is the FFT's
// own array (Spectrum::build) and needs no copy.
//
// Encodings. Each element is two components (re, im), stored as
//   float32  c itself;
//   int16    q = round((c - offset) / scale), decoded c = q scale + offset:
//            one linear map of every component onto the range of short, the
//            offset a whole number of steps so that 0 decodes to exactly 0;
//   half     h = fp16(c / scale), scale = max |c| / 2^15, decoded c = h scale:
//            relative precision 2^-11 over the whole dynamic range.
// Every decoding is affine per component, c = raw scale + offset (float32:
// scale 1, offset 0; half: offset 0), and the same map for all elements, so a
// weighted sum of elements decodes as scale sum w raw + offset sum w: the
// slice extractor sums raw values and applies the map once per sample
// (RawView).

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "common/fft.h"

namespace fwvr {

enum class SpectrumStorage { kFloat32, kInt16, kHalf };

SpectrumStorage parse_storage(const std::string& name);  // "float", "int16", "half"
std::string storage_name(SpectrumStorage storage);
std::vector<std::string> storage_names();

// What the gather reads: the raw components and the decoding map. `data`
// points to 2 row_len P_y P_z components of type float (kFloat32), int16_t
// (kInt16) or IEEE binary16 bits as uint16_t (kHalf).
struct RawView {
  SpectrumStorage storage = SpectrumStorage::kFloat32;
  const void* data = nullptr;
  const int* y_offset = nullptr;  // y_offset[n] for n in [-G, P_y + G] (already shifted by G)
  const int* z_offset = nullptr;
  float scale = 1.f, offset = 0.f;  // decoded component = raw scale + offset
};

// n values of a trivial type T from fftwf_malloc (FFTW's alignment), left
// uninitialised so that the first writer (a parallel pass) is also the first
// touch, with transparent huge pages asked for: on this project's VMs a
// first touch of fresh 4 KiB pages costs ~3 us each (360 ms for the 131 MB
// input of a 256^3 volume, on one thread), with huge pages 14 ms.
// HugeArray(n, kZero): zeros, the kernel's (fresh anonymous pages, 2 MiB
// aligned, never written by us) for large n, so a writer may skip the
// regions it wants zero and only touch their pages (touch_pages).
// An array can be taken over as one of another type over the same memory
// (reuse_as: what Spectrum::build does to encode the FFT's float array
// into two-byte storage in place) and its unused tail given back (trim).
enum class HugeFill { kUninitialised, kZero };

template <class T>
class HugeArray {
 public:
  HugeArray() = default;
  explicit HugeArray(size_t n, HugeFill fill = HugeFill::kUninitialised);
  T* data() { return data_.get(); }
  const T* data() const { return data_.get(); }
  size_t size() const { return size_; }
  T& operator[](size_t i) { return data_.get()[i]; }
  const T& operator[](size_t i) const { return data_.get()[i]; }

  // The same memory as n values of U (requires n sizeof(U) <= size()
  // sizeof(T)), its bytes unchanged; *this is left empty. The whole
  // allocation stays owned, and is freed as one, until trim().
  template <class U>
  HugeArray<U> reuse_as(size_t n) &&;
  // Gives the memory past size() back to the kernel where it is a mapping
  // (HugeFill::kZero, large): the bytes from size() sizeof(T) rounded up to
  // 2 MiB (whole huge pages stay whole) to the mapping's end are unmapped,
  // and the destructor unmaps the rest. fftwf_malloc memory (small arrays)
  // is kept whole.
  void trim();

 private:
  template <class U>
  friend class HugeArray;
  struct Free {
    size_t mapped_bytes = 0;  // > 0: a mapping of this size, else fftwf_malloc's
    void operator()(T* p) const;
  };
  std::unique_ptr<T, Free> data_;
  size_t size_ = 0;
};

// Writes a zero at `p` and at every 4 KiB boundary in [p, p + bytes): the
// first touch of those pages without writing the rest of them (for memory
// known to be zero, HugeFill::kZero). A page first touched by a read would
// be the kernel's shared zero page, and a write after it a second fault (on
// a huge zero page: a split into 4 KiB faults).
void touch_pages(void* p, size_t bytes);

class StoredSpectrum {
 public:
  static constexpr int kMaxKernelWidth = 8;
  static constexpr int kGhost = kMaxKernelWidth / 2 + 1;  // G
  static constexpr int kGhostLeft = 8;                    // L >= G, 32 bytes of float
  static int row_length(int px) { return (px / 2 + 1 + kGhostLeft + kGhost + 3) / 4 * 4; }

  StoredSpectrum() = default;
  // Rows for padded dims P in `storage`, the int16 / half maps chosen to cover
  // the component range [lo, hi] (ignored for float32); values unset until
  // encoded (the builder encodes every element once, in parallel).
  StoredSpectrum(const std::array<int, 3>& padded, SpectrumStorage storage, float lo, float hi);
  // Float32 rows for padded dims P over `values` (2 row_len P_y P_z floats
  // in this layout, taken over; ghosts still to be encoded).
  StoredSpectrum(const std::array<int, 3>& padded, HugeArray<float>&& values);
  // Two-byte rows (int16 or half) for padded dims P, the map chosen for
  // [lo, hi] as above, over the memory of `values` (the float array of
  // this layout, 2 row_len P_y P_z floats, taken over): element e's two
  // components at bytes [4e, 4e + 4), where its floats are at [8e, 8e + 8).
  // Values unset until encoded, in place (Spectrum::build: element e's
  // floats read before any write to bytes [8e, 8e + 8)), after which
  // release_float_tail() gives the upper half of the memory back.
  StoredSpectrum(const std::array<int, 3>& padded, SpectrumStorage storage, float lo, float hi,
                 HugeArray<float>&& values);
  // HugeArray::trim of the two-byte array (see above).
  void release_float_tail();
  // Rows for padded dims P whose values live in memory someone else owns
  // (server/spectrum_file.h: a read-only file mapping): `values` holds the
  // 2 row_len P_y P_z raw components, decoded by (scale, offset); `owner`
  // keeps them valid for the object's life. Read only: encode() must not be
  // called.
  StoredSpectrum(const std::array<int, 3>& padded, SpectrumStorage storage, float scale, float offset,
                 std::shared_ptr<const void> owner, const void* values);

  // Bytes of one element (two components) in `storage`.
  static size_t element_bytes(SpectrumStorage storage);

  SpectrumStorage storage() const { return storage_; }
  int row_len() const { return row_len_; }
  float scale() const { return scale_; }
  float offset() const { return offset_; }
  size_t bytes_held() const;
  // The raw components (2 row_len P_y P_z of the storage's type) and their
  // size in bytes: what a spectrum file holds.
  const void* values() const { return values_; }
  size_t value_bytes() const;
  // True when the values are someone else's (a mapped file).
  bool borrowed() const { return owner_ != nullptr; }

  // Element index of (kx, ky, kz), kx in [-G, P_x/2 + G], ky, kz in [-G, P + G].
  size_t element(int kx, int ky, int kz) const {
    return static_cast<size_t>(z_offset_[kz + kGhost]) + y_offset_[ky + kGhost] + (kx + kGhostLeft);
  }
  void encode(size_t e, cfloat c);
  cfloat decode(size_t e) const;
  // encode() of src[0, n) into elements e, e + 1, ... (the same bits), one
  // tight loop per storage (half by F16C where the CPU has it: the same
  // round-to-nearest-even as Imath's conversion; int16 by AVX2 in double,
  // the scalar loop's arithmetic 4 lanes at a time; both 8 double lanes at
  // a time by AVX-512 where the CPU has it). Returns
  // sum_i |decode(e + i) - src[i]|^2 in double: 0 for float32.
  double encode_row(size_t e, const cfloat* src, int n);

  RawView raw() const;

 private:
  void set_layout(const std::array<int, 3>& padded);
  void set_map(float lo, float hi);  // scale_, offset_, inv_scale_ of storage_ for [lo, hi]
  void point_values();               // values_ at the array in use

  SpectrumStorage storage_ = SpectrumStorage::kFloat32;
  int row_len_ = 0;
  size_t count_ = 0;                    // elements: row_len P_y P_z
  const void* values_ = nullptr;        // the array below that is in use, or the owner's
  std::shared_ptr<const void> owner_;   // borrowed values only
  // Two components (re, im) per element, row_len P_y P_z elements.
  HugeArray<float> f32_;
  HugeArray<int16_t> i16_;
  HugeArray<uint16_t> f16_;      // binary16 bits
  float scale_ = 1.f, offset_ = 0.f;
  double inv_scale_ = 1.0;
  std::vector<int> y_offset_, z_offset_;  // P + 2G + 1 entries each
};

}  // namespace fwvr
