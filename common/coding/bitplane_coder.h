#pragma once
// The embedded bit-plane coder's scan and context model, one template for
// both sides so that the encoder and the decoder cannot disagree on the
// schedule: BitplaneCoder<Side> codes one step (common/coding/coded_layout.h)
// at a time, Side being EncoderSide (codes the magnitudes it holds) or
// DecoderSide (learns them from the range decoder).
//
// Per coefficient of band b (u = c / step_b, q = floor(|u|), the deadzone
// quantiser) the coder holds: significant (q >= 2^p has been coded at some
// plane p), its sign, `value` = the bits of q known so far and `known` = the
// lowest known plane kp, so the decoder's magnitude estimate is the midpoint
//   |u'| = value + 2^kp / 2   (0 while insignificant).
// Passes of plane p, per 8 x 8 block (JPEG 2000's three fractional passes):
//   0 significance propagation: insignificant coefficients of an active block
//     with at least one significant neighbour (8-neighbourhood, current
//     state), significance bit, then the sign when it is 1;
//   1 refinement: coefficients significant before plane p, bit p of q;
//   2 cleanup: an inactive block (no significant coefficient yet) codes one
//     "becomes active" bit; an active block, and a block that just became
//     active, codes the significance of every coefficient not visited in
//     pass 0 (in a block that just became active, the last one is inferred
//     when all others stayed insignificant).
// Within a block the coefficients are taken row-major.
// Lazy refinement (layout.lazy_refinement, "FWC2"): a refinement bit of a
// coefficient refined before (value >= 2^(p+2), i.e. not its first
// refinement) is a raw bit (RangeEncoder::encode_raw), the adaptive context
// otherwise; those bits are close to P(0) = 1/2 (docs/coding.md gives the
// byte cost).
// Zero-block cleanup (layout.zero_block, FWC2 option bit 1), the
// significance coding of pass 2 by a two-level quadtree (SPECK / EZBC): an
// active block with candidates codes "something new here" first and stops
// at a 0; after a 1, and in a block that just became active, each 4 x 4
// quadrant with candidates (kQuadrant order) codes "something new in this
// quadrant" (the last one inferred 1 when all before were 0), and a
// quadrant's 1 is followed by its candidates row-major as above (the last
// inferred). Pass 2 thus codes about one symbol per active block and plane
// instead of one per insignificant coefficient (most of them zeros).
// Packed refinement (layout.packed_refinement, option bit 2, with lazy
// refinement): a block's first refinements (adaptive, row-major), then its
// later ones' raw bits, 8 coefficients (row-major) to one
// RangeEncoder::encode_raw_bits. Neither option changes a decision: after
// any step every form holds the same coefficients.
// Contexts (adaptive, common/coding/range_coder.h), per band class (0 the
// approximation, 1..3 the details D1..D3):
//   significance: 27 neighbourhood states (h = #significant W/E 0..2,
//     v = #N/S 0..2, d = #diagonal clamped to 0..2) x parent significant
//     (the coefficient (r/2, c/2) of the same kind one level coarser; none
//     for the approximation and level J);
//   sign: the states of the W and N neighbours (insignificant, +, -);
//   refinement: first refinement or later x any significant neighbour;
//   block: any 4-neighbour block active x parent block active;
//   zero-block: "something new in the block" by parent quadrant significant
//     over the candidates x more than 16 candidates; "something new in the
//     quadrant" by parent significant over it x the block just became active.
//
// Bit masks. Which coefficients a pass visits follows from three 64-bit
// masks per block (bit 8 r + c for the block's row r and column c): `sig`
// (significant), `visited` (coded in pass 0 of the current plane) and
// `valid` (inside the band; all 64 bits unless the band's side is not a
// multiple of 8). Pass 0 visits (dilate(sig) | halo) & valid & ~sig, the 3 x 3
// dilation within the block plus the neighbour blocks' edge coefficients,
// grown as coefficients become significant (only the ones after the current
// position, as a row-major scan would find them); pass 1 visits sig &
// ~visited (significant before plane p: those that became significant in
// this plane's pass 0 are the visited ones); pass 2 visits valid & ~sig &
// ~visited and clears visited. A pass thus touches only the coefficients it
// codes; the contexts still come from the per-coefficient flags (the
// neighbours' and the parent's significance, kParentSig).

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <memory>
#include <type_traits>
#include <utility>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "common/coding/coded_layout.h"
#include "common/coding/range_coder.h"

namespace fwvr::coding {

// A side codes through a cursor (common/coding/range_coder.h): a local copy
// of the range coder's state for the length of one step.
struct EncoderSide {
  static constexpr bool kEncode = true;
  using Cursor = RangeEncoder::Cursor;
  RangeEncoder* coder = nullptr;
  Cursor open() const { return coder->cursor(); }
  void close(const Cursor& c) const { coder->commit(c); }
  template <class Model>
  [[gnu::always_inline]] static int bit(Cursor& c, Model& m, int b) { c.encode(m, b); return b; }
  // A bit nothing branches on after (RangeEncoder::Cursor::encode_select).
  template <class Model>
  [[gnu::always_inline]] static int bit_select(Cursor& c, Model& m, int b) { c.encode_select(m, b); return b; }
  [[gnu::always_inline]] static int raw(Cursor& c, int b) { c.encode_raw(b); return b; }
  [[gnu::always_inline]] static uint32_t raw_bits(Cursor& c, uint32_t v, int n) { c.encode_raw_bits(v, n); return v; }
};

struct DecoderSide {
  static constexpr bool kEncode = false;
  using Cursor = RangeDecoder::Cursor;
  RangeDecoder* coder = nullptr;
  Cursor open() const { return coder->cursor(); }
  void close(const Cursor& c) const { coder->commit(c); }
  template <class Model>
  [[gnu::always_inline]] static int bit(Cursor& c, Model& m, int) { return c.decode(m); }
  template <class Model>
  [[gnu::always_inline]] static int bit_select(Cursor& c, Model& m, int) { return c.decode(m); }
  [[gnu::always_inline]] static int raw(Cursor& c, int) { return c.decode_raw(); }
  [[gnu::always_inline]] static uint32_t raw_bits(Cursor& c, uint32_t, int n) { return c.decode_raw_bits(n); }
};

// An allocator whose resize() leaves new elements uninitialised (the
// encoder's per-coefficient arrays are written in full before they are read;
// zeroing them first cost a memset of the whole view).
template <class T>
struct UninitialisedAllocator : std::allocator<T> {
  template <class U>
  struct rebind {
    using other = UninitialisedAllocator<U>;
  };
  UninitialisedAllocator() = default;
  template <class U>
  UninitialisedAllocator(const UninitialisedAllocator<U>&) {}
  template <class U>
  void construct(U* p) {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};
template <class T>
using UninitialisedVector = std::vector<T, UninitialisedAllocator<T>>;

struct StepPosition {
  int plane = 0, pass = 0, band = 0, block = 0;
};

// Coefficient state of one band.
struct BandCodingState {
  int size = 0;      // L
  int stride = 0;    // L + 2 (flags are padded by one on every side)
  int blocks = 0;    // blocks per side
  int cls = 0;       // context class: 0 approximation, 1..3 detail kind
  int parent = -1;   // index of the parent band in the layout, -1 for none
  int child = -1;    // index of the band whose parent this is, -1 for none
  bool dirty = false;             // changed since the decoder last took it
  std::vector<uint16_t> flags;    // (L+2)^2, row-major: kSig, kNeg, the kNb* neighbour bits, kParentSig
  // Per coefficient, block-major (coef_index: the 64 of a block together, bit
  // k of the block at block * 64 + k, so a pass indexes them by k alone):
  std::vector<uint32_t> value;    // blocks^2 x 64: known bits of q
  std::vector<uint8_t> known;     // blocks^2 x 64: lowest known plane
  std::vector<uint8_t> active;    // blocks^2
  std::vector<uint64_t> sig;      // blocks^2: significant, bit 8 r + c of the block
  std::vector<uint64_t> visited;  // blocks^2: coded in pass 0 of the current plane
  std::vector<uint64_t> refined;  // blocks^2: refined at some plane (packed refinement only)
  std::vector<uint64_t> valid;    // blocks^2: inside the band
  // Offset of bit k of a block from the block's first coefficient in `flags`: (k / 8) stride + k % 8.
  std::array<int32_t, 64> flag_offset{};
  // Where block i = by * blocks + bx lies, so that no pass divides by `blocks` (a 32-bit idiv per use, ~14 k
  // per 256^2 encode): place[i] below, set up with the band's size (kept by the reusing constructor where the
  // size is the same); child_flag where place_child_stride is the child band's stride, parent_block where
  // place_parent_blocks is the parent band's blocks per side (-1: not set up).
  struct BlockPlace {
    int32_t flag = 0;          // flag_index(8 by, 8 bx): the block's first coefficient in `flags`
    int32_t child_flag = 0;    // the child band's flag_index(16 by, 16 bx): its children's corner (with a child)
    int32_t parent_block = 0;  // the parent band's block (min(by / 2, n - 1), min(bx / 2, n - 1)) (with a parent)
    uint16_t bx = 0, by = 0;   // block column and row
  };
  std::vector<BlockPlace> place;  // blocks^2
  int place_child_stride = -1;
  int place_parent_blocks = -1;
  // Encoder only (block-major as value):
  // (resize() leaves them uninitialised; entries outside the band are never read)
  UninitialisedVector<uint32_t> mag;  // blocks^2 x 64: q
  UninitialisedVector<uint8_t> top;   // blocks^2 x 64: bit_width(q), so q >= 2^p is top > p (above_plane)
  UninitialisedVector<double> absu;   // blocks^2 x 64: |u| (double, as the error sum that starts from sum |u|^2)
  std::vector<uint8_t> block_top; // blocks^2: floor(log2(max q)) + 1 over the block (0: all zero)
  // blocks^2: the block context (BitplaneCoder::block_context, 2 any 4-neighbour block active + parent block
  // active), kept up to date as blocks become active instead of recomputed per inactive block's symbol.
  std::vector<uint8_t> block_ctx;
  int ctx_child = -1;  // the band whose parent is this one (as `child`, but whatever its size), -1 for none

  size_t flag_index(int r, int c) const { return static_cast<size_t>(r + 1) * stride + (c + 1); }
  size_t coef_index(int r, int c) const {
    return (static_cast<size_t>(r / 8) * blocks + c / 8) * 64 + static_cast<size_t>(r % 8) * 8 + c % 8;
  }
};

// Per-coefficient flags: significant, negative, which of the 8 neighbours
// is significant (set on the neighbours when a coefficient becomes
// significant), and whether the parent (r / 2, c / 2 of the parent band) is
// (set on the 4 children when a coefficient becomes significant): a
// significance context is one load and a table look-up.
inline constexpr uint16_t kSig = 1, kNeg = 2;
inline constexpr uint16_t kNbW = 4, kNbE = 8, kNbN = 16, kNbS = 32;
inline constexpr uint16_t kNbNW = 64, kNbNE = 128, kNbSW = 256, kNbSE = 512;
inline constexpr uint16_t kParentSig = 1024;
inline constexpr uint16_t kNb4 = kNbW | kNbE | kNbN | kNbS;

// Significance context index of a whole flag word f (every flag is below
// 2^11; kSig and kNeg, its bits 0 and 1, are ignored): with n = f >> 2 (the
// neighbour bits and, as bit 8, kParentSig), parent * 27 + h * 9 + v * 3 +
// min(d, 2), the index into CodingContexts::sig[cls] as
// [parent][neighbourhood]. Indexed by f itself, so that a context is one
// load (no shift and mask).
inline constexpr int kFlagWords = 2048;
static_assert((kParentSig << 1) == kFlagWords, "kNeighbourContexts covers every flag word");
inline constexpr struct NeighbourContexts {
  uint8_t ctx[kFlagWords] = {};
  constexpr NeighbourContexts() {
    for (int f = 0; f < kFlagWords; ++f) {
      const int n = f >> 2;
      const int h = (n & 1) + ((n >> 1) & 1), v = ((n >> 2) & 1) + ((n >> 3) & 1);
      const int d = ((n >> 4) & 1) + ((n >> 5) & 1) + ((n >> 6) & 1) + ((n >> 7) & 1);
      ctx[f] = static_cast<uint8_t>((n >> 8) * 27 + h * 9 + v * 3 + (d < 2 ? d : 2));
    }
  }
} kNeighbourContexts;

template <class Model>
struct CodingContexts {
  Model sig[4][2][27];
  Model sign[4][9];
  Model refine[4][4];
  Model block[4][4];
  // Zero-block cleanup: "something new in this active block" by (parent
  // any, many candidates); "something new in this quadrant" by (parent any,
  // the block just became active).
  Model any[4][4];
  Model quad[4][4];

  template <class F>
  void for_each(F f) {
    for (auto& a : sig)
      for (auto& b : a)
        for (Model& m : b) f(m);
    for (auto& a : sign)
      for (Model& m : a) f(m);
    for (auto& a : refine)
      for (Model& m : a) f(m);
    for (auto& a : block)
      for (Model& m : a) f(m);
    for (auto& a : any)
      for (Model& m : a) f(m);
    for (auto& a : quad)
      for (Model& m : a) f(m);
  }
};

// The four 4 x 4 quadrants of an 8 x 8 block (bit 8 r + c), in coding order.
inline constexpr uint64_t kQuadrant[4] = {0x000000000F0F0F0Full, 0x00000000F0F0F0F0ull, 0x0F0F0F0F00000000ull,
                                          0xF0F0F0F000000000ull};

// Masks of an 8 x 8 block, bit 8 r + c.
inline constexpr uint64_t kColumn0 = 0x0101010101010101ull;  // c = 0 of every row
inline constexpr uint64_t kColumn7 = 0x8080808080808080ull;  // c = 7 of every row

// Every position within one step (8-neighbourhood) of a bit of m, m included, inside the block.
inline uint64_t dilate(uint64_t m) {
  const uint64_t h = m | ((m << 1) & ~kColumn0) | ((m >> 1) & ~kColumn7);
  return h | (h << 8) | (h >> 8);
}

// One row's 8 bits spread by one column each way (inside the row).
inline uint64_t dilate_row(uint64_t row) { return (row | (row << 1) | (row >> 1)) & 0xFFull; }

inline int lowest_bit(uint64_t m) { return __builtin_ctzll(m); }

// The propagation pass's new candidates when coefficient k becomes
// significant: its in-block neighbours after it in scan order (bits above k,
// none for k = 63) that are valid and not yet significant.
inline uint64_t later_candidates(int k, uint64_t valid, uint64_t sig) {
  return dilate(1ull << k) & valid & ~sig & ~((2ull << k) - 1);
}

// The 4 x 4 quadrant (qr, qc) of an 8 x 8 mask, each bit doubled along both
// axes into a whole 8 x 8 mask: a parent block's significance as seen by
// the child block that covers that quadrant (child (r, c) has parent (r / 2, c / 2)).
inline uint64_t upsample_quadrant(uint64_t m, int qr, int qc) {
  // The quadrant's 4 rows as the low nibbles of 4 bytes; in each byte bit i
  // to bits 2i and 2i + 1; then byte j to bytes 2j and 2j + 1 (shifts and
  // masks, no loop or table).
  uint64_t x = (m >> (32 * qr + 4 * qc)) & 0x0F0F0F0Full;
  x = (x | (x << 2)) & 0x33333333ull;
  x = (x | (x << 1)) & 0x55555555ull;
  x |= x << 1;
  x = (x | (x << 16)) & 0x0000FFFF0000FFFFull;
  x = (x | (x << 8)) & 0x00FF00FF00FF00FFull;
  return x | (x << 8);
}

// Bit k set where top[k] > p, for the 64 bytes of a block (the encoder's
// "q >= 2^p" test of every coefficient at once).
inline uint64_t above_plane(const uint8_t* top, int p) {
#if defined(__SSE2__)
  const __m128i t = _mm_set1_epi8(static_cast<char>(p));
  uint64_t m = 0;
  for (int i = 0; i < 4; ++i) {
    const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(top + 16 * i));
    m |= static_cast<uint64_t>(static_cast<uint16_t>(_mm_movemask_epi8(_mm_cmpgt_epi8(v, t)))) << (16 * i);
  }
  return m;
#else
  uint64_t m = 0;
  for (int k = 0; k < 64; ++k) m |= static_cast<uint64_t>(top[k] > p) << k;
  return m;
#endif
}
inline int highest_bit(uint64_t m) { return 63 - __builtin_clzll(m); }

// The encoder's packed refinement of one block at plane p (mid = 2^p),
// without the coding: for each coefficient k in m (the block's refinements:
// significant before p), bit p of q = mag[k] as bit k of `bits`, value[k]
// |= q & mid, known[k] = p, and the sum of |d| = |absu[k] - (value[k] +
// mid)| (value before the update; the refinement error of refinement_block)
// in a fixed order that SIMD lanes keep: lane j = k % 4 sums its k in
// increasing order, then (lane 0 + lane 2) + (lane 1 + lane 3). `w` holds
// the bits of `later` (a subset of m), bit i the i-th of them in increasing
// k (the packed groups' raw bits). The arrays are a block's 64 entries
// (block-major); entries outside m are read, never changed (nor used: the
// AVX2 kernel masks them out whatever they hold). Every kernel gives the
// same bits (tests/common/bitplane_coder_test.cpp); the order differs from
// a single sum over m in the last bits of the error sum only.
struct RefineResult {
  uint64_t bits = 0;  // bit k: bit p of mag[k], for k in m
  uint64_t w = 0;     // the bits of `later`, compressed to its order
  double sum = 0;     // sum of |d| over m, in the order above
};
using RefineKernel = RefineResult (*)(uint32_t* value, uint8_t* known, const uint32_t* mag, const double* absu,
                                      uint64_t m, uint64_t later, int p);

// The reference kernel (every CPU).
inline RefineResult refine_block_scalar(uint32_t* value, uint8_t* known, const uint32_t* mag, const double* absu,
                                        uint64_t m, uint64_t later, int p) {
  const uint32_t mid = 1u << p;
  double acc[4] = {0, 0, 0, 0};
  RefineResult r;
  for (uint64_t t = m; t; t &= t - 1) {
    const int k = __builtin_ctzll(t);
    const uint32_t v = value[k], q = mag[k];
    r.bits |= static_cast<uint64_t>((q >> p) & 1u) << k;
    acc[k & 3] += std::fabs(absu[k] - static_cast<double>(v + mid));
    value[k] = v | (q & mid);
    known[k] = static_cast<uint8_t>(p);
  }
  int i = 0;
  for (uint64_t t = later; t; t &= t - 1, ++i) r.w |= ((r.bits >> __builtin_ctzll(t)) & 1u) << i;
  r.sum = (acc[0] + acc[2]) + (acc[1] + acc[3]);
  return r;
}

#if defined(__x86_64__)
// AVX2 + BMI2: a row of 8 coefficients per step, the rows that hold a bit
// of m: the lanes outside m add +0.0 to their sum (exact: every sum is >= 0)
// and store back what they held. |d| as the scalar kernel's: value + mid <
// 2^31 for a significant coefficient (q < 2^30), so the signed 32-bit
// conversion is the unsigned one, and the subtraction and the sums are the
// same double operations in the same order per lane.
[[gnu::target("avx2,bmi2")]] inline RefineResult refine_block_avx2(uint32_t* value, uint8_t* known,
                                                                   const uint32_t* mag, const double* absu,
                                                                   uint64_t m, uint64_t later, int p) {
  const uint32_t mid = 1u << p;
  const __m256i vmid = _mm256_set1_epi32(static_cast<int>(mid));
  const __m256i lane_bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
  const __m128i to_top = _mm_cvtsi32_si128(31 - p);  // bit p to the sign bit
  const __m256d abs_mask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7FFFFFFFFFFFFFFFll));
  const uint64_t known_p = 0x0101010101010101ull * static_cast<uint8_t>(p);
  __m256d acc = _mm256_setzero_pd();
  uint64_t bits = 0;
  for (uint64_t rows = m; rows;) {
    const int r = __builtin_ctzll(rows) >> 3;
    rows &= ~(0xFFull << (8 * r));
    const uint32_t mr = static_cast<uint32_t>(m >> (8 * r)) & 0xFFu;
    const __m256i sel = _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(static_cast<int>(mr)), lane_bit), lane_bit);
    const __m256i q = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(mag + 8 * r));
    const __m256i v = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(value + 8 * r));
    bits |= static_cast<uint64_t>(static_cast<uint32_t>(_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_sll_epi32(q, to_top)))))
            << (8 * r);
    const __m256i vm = _mm256_add_epi32(v, vmid);
    const __m256d d0 = _mm256_sub_pd(_mm256_loadu_pd(absu + 8 * r), _mm256_cvtepi32_pd(_mm256_castsi256_si128(vm)));
    const __m256d d1 = _mm256_sub_pd(_mm256_loadu_pd(absu + 8 * r + 4), _mm256_cvtepi32_pd(_mm256_extracti128_si256(vm, 1)));
    const __m256d s0 = _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm256_castsi256_si128(sel)));
    const __m256d s1 = _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm256_extracti128_si256(sel, 1)));
    acc = _mm256_add_pd(acc, _mm256_and_pd(_mm256_and_pd(d0, abs_mask), s0));
    acc = _mm256_add_pd(acc, _mm256_and_pd(_mm256_and_pd(d1, abs_mask), s1));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(value + 8 * r),
                        _mm256_or_si256(v, _mm256_and_si256(_mm256_and_si256(q, vmid), sel)));
    uint64_t kn;
    __builtin_memcpy(&kn, known + 8 * r, 8);
    const uint64_t bytes = _pdep_u64(mr, 0x0101010101010101ull) * 0xFFu;
    kn = (kn & ~bytes) | (known_p & bytes);
    __builtin_memcpy(known + 8 * r, &kn, 8);
  }
  const __m128d lo = _mm256_castpd256_pd128(acc), hi = _mm256_extractf128_pd(acc, 1);
  const __m128d s = _mm_add_pd(lo, hi);  // (lane 0 + lane 2, lane 1 + lane 3)
  RefineResult out;
  out.bits = bits & m;
  out.w = _pext_u64(bits, later);
  out.sum = _mm_cvtsd_f64(s) + _mm_cvtsd_f64(_mm_unpackhi_pd(s, s));
  return out;
}
#endif

// The fastest kernel this CPU runs (AVX2 and BMI2 picked at run time; the
// scalar kernel elsewhere, and where `force_scalar`).
inline RefineKernel refine_kernel(bool force_scalar = false) {
#if defined(__x86_64__)
  if (!force_scalar && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("bmi2")) return refine_block_avx2;
#endif
  (void)force_scalar;
  return refine_block_scalar;
}

// Model: the adaptive binary model of every context (common/coding/range_coder.h):
// ConfigurableBit reads every layout; AdaptiveBit or SingleBit only the
// layouts of their kind (layout.one_estimator), faster (the encoder's choice).
template <class Side, class Model = ConfigurableBit>
class BitplaneCoder {
 public:
  explicit BitplaneCoder(const CodedLayout& layout) : layout_(layout) { set_up(false); }

  // The encoder's form: takes the band states of an earlier coder
  // (take_states(), possibly of another layout) and keeps the arrays of each
  // band b whose size is the same, so that a thread's views in a row neither
  // allocate nor clear the per-coefficient arrays. It resets only what the
  // encoder reads before writing: the per-band fields and the block arrays
  // (active, sig, visited, refined; `valid` is kept where the size is). The
  // caller stores every flag inside each band before the first step (the
  // quantiser's rows do, server/quantiser.h); `value` and `known` keep old
  // entries where nothing was set in this view (the encoder reads them only
  // for significant coefficients); the padding flags keep old neighbour
  // bits, never read (a padding cell is read only for kSig and kNeg, which
  // nothing sets there).
  BitplaneCoder(const CodedLayout& layout, std::vector<BandCodingState>&& reuse)
      : layout_(layout), bands_(std::move(reuse)) {
    static_assert(Side::kEncode, "only the encoder writes every flag before coding");
    set_up(true);
  }

  // The band states, for a later coder's reusing constructor (this coder
  // must not code after it).
  std::vector<BandCodingState> take_states() { return std::move(bands_); }

  // Re-reads layout.planes (the encoder knows them only after quantising
  // into the state); before the first step only.
  void restart() {
    assert(steps_done_ == 0);
    total_steps_ = layout_.total_steps();
    pos_ = StepPosition{};
    if (layout_.planes > 0) pos_.plane = layout_.planes - 1;
  }

  Side side;
  std::vector<BandCodingState>& bands() { return bands_; }
  const std::vector<BandCodingState>& bands() const { return bands_; }
  uint64_t steps_done() const { return steps_done_; }
  uint64_t total_steps() const { return total_steps_; }
  bool finished() const { return steps_done_ >= total_steps_; }
  // Encoder: squared error in u units summed over every coefficient, of the
  // decoder's estimate after the steps done (image MSE = delta^2 * this / M^2).
  double error_sum() const { return error_sum_; }
  void set_error_sum(double e) { error_sum_ = e; }

  // Codes the next step of the schedule.
  void code_step() {
    assert(!finished());
    run(1, [](uint64_t, uint64_t, double) { return true; });
  }

  // Codes at most n steps (fewer at the end of the schedule), calling
  // after(position, final_bytes, error_sum) after each step that coded a
  // symbol and after the last one (a step that codes nothing changes none of
  // the three, and steps_done() is the step count either way): position the
  // coder's byte position (encoder: the decoder's position after the step,
  // RangeEncoder::decoder_position; decoder: bytes read, more than held on
  // an overrun), final_bytes the encoder's RangeEncoder::final_bytes (0 on
  // the decoder), error_sum as error_sum(). Stops after a step where after()
  // returns false. The range coder's state and the error sum live in locals
  // for the whole run (the same operations in the same order as step by
  // step, so the same bytes and sums), and the schedule is walked by nested
  // loops instead of a position advanced per step.
  template <class After>
  void run(uint64_t n, After&& after) {
    n = std::min(n, total_steps_ - steps_done_);
    if (n == 0) return;
    Cursor c = side.open();
    double err = error_sum_;
    bool go = true;
    // The steps of this run in a local (the member is stored before each
    // after(), which may read steps_done(), and at the end): the passes'
    // stores through pointers made the compiler reload and store the member
    // at every step.
    const uint64_t first = steps_done_;
    uint64_t done = 0;
    while (go) {
      BandCodingState& s = bands_[pos_.band];
      const int blocks = s.blocks * s.blocks, p = pos_.plane;
      int block = pos_.block;
      // One band of one pass: its blocks from pos_.block on.
      auto band = [&](auto pass) {
        while (block < blocks) {
          const bool coded = pass(block);
          ++block;
          ++done;
          if (coded || done == n) {
            steps_done_ = first + done;
            if (!after(c.position(), c.final_bytes(), err)) n = done;
          }
          if (done == n) {
            go = false;
            return;
          }
        }
      };
      switch (pos_.pass) {
        case 0: band([&](int blk) { return propagation(c, err, s, p, blk); }); break;
        case 1: band([&](int blk) { return refinement(c, err, s, p, blk); }); break;
        default: band([&](int blk) { return cleanup(c, err, s, p, blk); }); break;
      }
      pos_.block = block;
      if (block == blocks) advance();  // pos_.block = blocks - 1 + 1: the next band
    }
    steps_done_ = first + done;
    side.close(c);
    error_sum_ = err;
  }

 private:
  using Cursor = typename Side::Cursor;

  // The constructors' set-up; reuse: bands_ holds an earlier coder's states.
  void set_up(bool reuse) {
    if constexpr (std::is_same_v<Model, ConfigurableBit>) {
      ctx_.for_each([&](Model& m) { m.configure(layout_.one_estimator); });
    } else {
      assert((layout_.one_estimator == std::is_same_v<Model, SingleBit>));
    }
    const CodedLayout& layout = layout_;
    const int nb = static_cast<int>(layout.bands.size());
    bands_.resize(nb);
    for (int b = 0; b < nb; ++b) {
      BandCodingState& s = bands_[b];
      const CodedBandInfo& info = layout.bands[b];
      const bool same = reuse && s.size == info.size;  // flags, value, known and valid of this size
      s.size = info.size;
      s.stride = info.size + 2;
      s.blocks = layout.blocks_per_side(b);
      s.cls = static_cast<int>(info.kind);
      s.parent = -1;
      s.child = -1;
      s.dirty = false;
      // Parent: same kind, one level coarser (detail bands below the top level J + K).
      if (info.kind != BandKind::kApproximation && info.level < layout.levels + layout.spatial_levels) s.parent = b - 3;
      const size_t nblocks = static_cast<size_t>(s.blocks) * s.blocks;
      if (!reuse) {
        s.flags.assign(static_cast<size_t>(s.stride) * s.stride, 0);
        s.value.assign(nblocks * 64, 0);
        s.known.assign(nblocks * 64, 0);
      } else if (!same) {
        s.flags.assign(static_cast<size_t>(s.stride) * s.stride, 0);
        s.value.resize(nblocks * 64);
        s.known.resize(nblocks * 64);
      }
      for (int k = 0; k < 64; ++k) s.flag_offset[k] = (k >> 3) * s.stride + (k & 7);
      s.active.assign(nblocks, 0);
      s.sig.assign(nblocks, 0);
      s.visited.assign(nblocks, 0);
      if (layout.packed_refinement) s.refined.assign(nblocks, 0);
      if (same) continue;
      s.place.resize(nblocks);
      s.place_child_stride = -1;
      s.place_parent_blocks = -1;
      for (int by = 0; by < s.blocks; ++by)
        for (int bx = 0; bx < s.blocks; ++bx) {
          BandCodingState::BlockPlace& pl = s.place[static_cast<size_t>(by) * s.blocks + bx];
          pl.flag = static_cast<int32_t>(s.flag_index(by * kBlockSide, bx * kBlockSide));
          pl.bx = static_cast<uint16_t>(bx);
          pl.by = static_cast<uint16_t>(by);
        }
      s.valid.resize(nblocks);
      for (int by = 0; by < s.blocks; ++by)
        for (int bx = 0; bx < s.blocks; ++bx) {
          const int rows = std::min(kBlockSide, s.size - by * kBlockSide);
          const int cols = std::min(kBlockSide, s.size - bx * kBlockSide);
          const uint64_t row = cols == 8 ? 0xFFull : (1ull << cols) - 1;
          uint64_t m = 0;
          for (int r = 0; r < rows; ++r) m |= row << (8 * r);
          s.valid[static_cast<size_t>(by) * s.blocks + bx] = m;
        }
    }
    // The children of (r, c) are (2 r .. 2 r + 1, 2 c .. 2 c + 1): a band's
    // side is exactly twice its parent's in every layout validate_layout
    // accepts; a band that is not gets no child marks (none written outside
    // the child's flags).
    for (int b = 0; b < nb; ++b) {
      const int pb = bands_[b].parent;
      assert(pb < 0 || bands_[b].size == 2 * bands_[pb].size);
      if (pb >= 0 && bands_[b].size == 2 * bands_[pb].size) bands_[pb].child = b;
    }
    // The places' child and parent entries (the relatives' shapes may change where a band's size does not).
    for (int b = 0; b < nb; ++b) {
      BandCodingState& s = bands_[b];
      if (s.child >= 0 && s.place_child_stride != bands_[s.child].stride) {
        const BandCodingState& cs = bands_[s.child];
        for (BandCodingState::BlockPlace& pl : s.place)
          pl.child_flag = static_cast<int32_t>(cs.flag_index(2 * pl.by * kBlockSide, 2 * pl.bx * kBlockSide));
        s.place_child_stride = cs.stride;
      }
      if (s.parent >= 0 && s.place_parent_blocks != bands_[s.parent].blocks) {
        const int pn = bands_[s.parent].blocks;
        for (BandCodingState::BlockPlace& pl : s.place)
          pl.parent_block = std::min(pl.by >> 1, pn - 1) * pn + std::min(pl.bx >> 1, pn - 1);
        s.place_parent_blocks = pn;
      }
    }
    if constexpr (Side::kEncode) {
      for (BandCodingState& s : bands_) {
        s.block_ctx.assign(static_cast<size_t>(s.blocks) * s.blocks, 0);
        s.ctx_child = -1;
      }
      for (int b = 0; b < nb; ++b)
        if (bands_[b].parent >= 0) bands_[bands_[b].parent].ctx_child = b;
    }
    lazy_ = layout.lazy_refinement;
    zero_block_ = layout.zero_block;
    packed_ = layout.packed_refinement;
    total_blocks_ = layout.total_blocks();
    total_steps_ = layout.total_steps();
    if (layout.planes > 0) pos_.plane = layout.planes - 1;
  }

  // From the end of a band (pos_.block == its block count) to the next band.
  void advance() {
    pos_.block = 0;
    if (++pos_.band < static_cast<int>(bands_.size())) return;
    pos_.band = 0;
    if (++pos_.pass < 3) return;
    pos_.pass = 0;
    --pos_.plane;
  }

  // h = #significant W/E, v = #N/S, d = #diagonal (clamped to 2): h * 9 + v * 3 + d.
  // With the parent: parent * 27 + h * 9 + v * 3 + d, the index into ctx_.sig[cls].
  static int sig_context(uint16_t f) {
    assert(f < kFlagWords);
    return kNeighbourContexts.ctx[f];
  }

  // 0 insignificant, 1 positive, 2 negative, from kSig | kNeg (the encoder
  // pre-sets kNeg on insignificant coefficients: state 0 all the same).
  static constexpr int sign_state(uint16_t f) { return (0x2010 >> (4 * (f & 3))) & 3; }

  // The sign context of a coefficient whose W and N neighbours have flags w
  // and n: sign_state(w) * 3 + sign_state(n), one look-up of their kSig | kNeg bits.
  static int sign_context(uint16_t w, uint16_t n) {
    static constexpr struct Table {
      uint8_t ctx[16] = {};
      constexpr Table() {
        for (int i = 0; i < 16; ++i) ctx[i] = static_cast<uint8_t>(sign_state(i >> 2) * 3 + sign_state(i & 3));
      }
    } kTable;
    return kTable.ctx[(w & 3) * 4 + (n & 3)];
  }

  // Bit k of a block became significant: tell its 4 children, the 2 x 2
  // cells at (2 r, 2 c) of the child band (child: the child band's flags at
  // twice the block's corner).
  static void mark_children(uint16_t* child, int cs, int k) {
    uint16_t* const g = child + 2 * ((k >> 3) * cs + (k & 7));
    g[0] |= kParentSig;
    g[1] |= kParentSig;
    g[cs] |= kParentSig;
    g[cs + 1] |= kParentSig;
  }

  // f became significant: tell its 8 neighbours (padding cells included, never read as coefficients).
  static void mark_neighbours(uint16_t* f, int st) {
    f[1] |= kNbW;
    f[-1] |= kNbE;
    f[st] |= kNbN;
    f[-st] |= kNbS;
    f[st + 1] |= kNbNW;
    f[st - 1] |= kNbNE;
    f[-st + 1] |= kNbSW;
    f[-st - 1] |= kNbSE;
  }

  // One block, as the passes see it: bit k of the block is f[flag_offset[k]],
  // value[k], known[k] (mag[k], absu[k]); whether its parent is significant
  // is the flag kParentSig (set when the parent becomes significant; the
  // parent band is coded before the child in every pass, so it is the
  // parent's state of the current pass, as the parent mask was); `child`
  // points to where the block's coefficients mark their children; the
  // block's significance mask; encoder: bit k of `above` is q >= 2^p. All of
  // it in locals of the pass, which the compiler keeps in registers.
  struct Block {
    uint16_t* f = nullptr;
    int stride = 0;
    const int32_t* flag_offset = nullptr;
    uint32_t* value = nullptr;
    uint8_t* known = nullptr;
    const uint32_t* mag = nullptr;  // encoder
    const double* absu = nullptr;   // encoder
    Model* sig_ctx = nullptr;   // ctx_.sig[cls]: [parent][neighbourhood]
    Model* sign_ctx = nullptr;  // ctx_.sign[cls]
    uint16_t* child = nullptr;  // child band's flags at (2 r0, 2 c0) of the block, nullptr for none
    int child_stride = 0;
    uint64_t sig = 0;
    uint64_t above = 0;             // encoder
  };

  Block block_of(BandCodingState& s, int block, int p) {
    const BandCodingState::BlockPlace& pl = s.place[block];
    Block b;
    b.f = &s.flags[pl.flag];
    b.stride = s.stride;
    b.flag_offset = s.flag_offset.data();
    const size_t i = static_cast<size_t>(block) * 64;
    b.value = s.value.data() + i;
    b.known = s.known.data() + i;
    if constexpr (Side::kEncode) {
      b.mag = s.mag.data() + i;
      b.absu = s.absu.data() + i;
      b.above = above_plane(s.top.data() + i, p);
    }
    if (s.child >= 0) {
      BandCodingState& cs = bands_[s.child];
      b.child = &cs.flags[pl.child_flag];
      b.child_stride = cs.stride;
    }
    b.sig_ctx = &ctx_.sig[s.cls][0][0];
    b.sign_ctx = &ctx_.sign[s.cls][0];
    b.sig = s.sig[block];
    return b;
  }

  // Significance of bit k of block b at plane p, with its sign if 1 (then b.sig
  // gets bit k). forced >= 0: the bit is known (inferred) and not coded.
  // kMostlyZero: a hint for the branch layout (the cleanup pass).
  template <bool kMostlyZero = false>
  [[gnu::always_inline]] static int code_significance(Cursor& c, double& err, Block& b, int k, int p,
                                                      int forced = -1) {
    uint16_t* f = b.f + b.flag_offset[k];
    const int i = k;
    int bit = 0;
    if (forced >= 0) {
      bit = forced;
    } else {
      if constexpr (Side::kEncode) bit = static_cast<int>((b.above >> k) & 1);
      bit = Side::bit(c, b.sig_ctx[sig_context(*f)], bit);
    }
    if (kMostlyZero ? __builtin_expect(!bit, 1) : !bit) return 0;
    const int sctx = sign_context(f[-1], f[-b.stride]);
    int neg = 0;
    if constexpr (Side::kEncode) neg = (*f & kNeg) ? 1 : 0;  // the encoder pre-sets kNeg
    neg = Side::bit_select(c, b.sign_ctx[sctx], neg);
    b.sig |= 1ull << k;
    const double u = Side::kEncode ? b.absu[i] : 0.0;
    if (b.child) mark_children(b.child, b.child_stride, k);
    const double change = set_significant(f, b.stride, b.value + i, b.known + i, p, neg, u);
    if constexpr (Side::kEncode) err += change;
    return 1;
  }

  // The bookkeeping of a coefficient that became significant at plane p,
  // out of line (and given no reference to the pass's locals) so that the
  // loops over the zeros keep their values in registers. Returns the change
  // of the encoder's error sum, (u - 1.5 2^p)^2 - u^2.
  [[gnu::noinline]] static double set_significant(uint16_t* f, int stride, uint32_t* value, uint8_t* known, int p,
                                                  int neg, double u) {
    *f = static_cast<uint16_t>((*f & ~kNeg) | kSig | (neg ? kNeg : 0));
    mark_neighbours(f, stride);
    *value = 1u << p;
    *known = static_cast<uint8_t>(p);
    const double r1 = 1.5 * static_cast<double>(1u << p);
    return (u - r1) * (u - r1) - u * u;
  }

  // The significant coefficients of the 8 neighbour blocks that touch
  // `block`, as positions of `block` (a coefficient on the W block's column 7
  // marks rows r - 1 .. r + 1 of column 0, and so on); 0 beyond the band.
  uint64_t halo(const BandCodingState& s, int block) const {
    const int n = s.blocks, by = s.place[block].by, bx = s.place[block].bx;
    const uint64_t* g = s.sig.data();
    const bool w = bx > 0, e = bx + 1 < n, up = by > 0, dn = by + 1 < n;
    uint64_t h = 0, col = 0;
    if (w) col |= (g[block - 1] & kColumn7) >> 7;
    if (e) {
      const uint64_t x = (g[block + 1] & kColumn0) << 7;
      col |= x;
    }
    h |= col | (col << 8) | (col >> 8);
    if (up) {
      h |= dilate_row(g[block - n] >> 56);
      if (w) h |= (g[block - n - 1] >> 63) & 1ull;
      if (e) h |= ((g[block - n + 1] >> 56) & 1ull) << 7;
    }
    if (dn) {
      h |= dilate_row(g[block + n] & 0xFFull) << 56;
      if (w) h |= ((g[block + n - 1] >> 7) & 1ull) << 56;
      if (e) h |= (g[block + n + 1] & 1ull) << 63;
    }
    return h;
  }

  // Each pass: an inline test of whether the block codes anything in it,
  // then a separate (noinline) function for the block's symbols, which
  // copies the cursor and the error sum into its own locals: in one function
  // with the whole run() the compiler spilled range and low to the stack.
  // (Each returns whether the block coded a symbol.)
  [[gnu::always_inline]] bool propagation(Cursor& c, double& err, BandCodingState& s, int p, int block) {
    if (!s.active[block]) return false;
    const uint64_t valid = s.valid[block];
    const uint64_t sig0 = s.sig[block];
    if (sig0 == valid) return false;  // every coefficient significant: nothing for passes 0 and 2
    const uint64_t cand = (dilate(sig0) | halo(s, block)) & valid & ~sig0;
    if (!cand) return false;
    propagation_block(c, err, s, p, block, cand);
    return true;
  }

  // The lean significance loops (propagation, zero-block cleanup): the hot
  // loop holds only the cursor, the candidates, the masks and two pointers;
  // what a 1 needs (the sign, the state, the error) is in a Cold record
  // handed to an out-of-line function, so that the loop's values stay in
  // registers (with the whole Block in the loop they were spilled to the
  // stack at every symbol). The same symbols in the same order as
  // code_significance.
  struct Cold {
    uint16_t* f0 = nullptr;  // flags of the block's first coefficient
    int stride = 0;
    int p = 0;
    uint32_t mid = 0;  // 2^p
    double r1 = 0;     // encoder: 1.5 2^p, the estimate of a coefficient that becomes significant at p
    uint32_t* value = nullptr;
    uint8_t* known = nullptr;
    const double* absu = nullptr;  // encoder
    Model* sign_ctx = nullptr;
    uint16_t* child = nullptr;  // as Block::child
    int child_stride = 0;
    uint64_t sig = 0;
    double err = 0;
  };

  Cold cold_of(BandCodingState& s, int block, int p, double err) {
    Cold x;
    const size_t base = static_cast<size_t>(block) * 64;
    const BandCodingState::BlockPlace& pl = s.place[block];
    x.f0 = &s.flags[pl.flag];
    x.stride = s.stride;
    x.p = p;
    x.mid = 1u << p;
    if constexpr (Side::kEncode) x.r1 = 1.5 * static_cast<double>(1u << p);
    x.value = s.value.data() + base;
    x.known = s.known.data() + base;
    if constexpr (Side::kEncode) x.absu = s.absu.data() + base;
    x.sign_ctx = &ctx_.sign[s.cls][0];
    if (s.child >= 0) {
      BandCodingState& cs = bands_[s.child];
      x.child = &cs.flags[pl.child_flag];
      x.child_stride = cs.stride;
    }
    x.sig = s.sig[block];
    x.err = err;
    return x;
  }

  // Coefficient k (flags f) became significant: its sign, then the state.
  [[gnu::noinline]] static void became_significant(Cursor& c, Cold& x, uint16_t* f, int k) {
    const int sctx = sign_context(f[-1], f[-x.stride]);
    int neg = 0;
    if constexpr (Side::kEncode) neg = (*f & kNeg) ? 1 : 0;  // the encoder pre-sets kNeg
    neg = Side::bit_select(c, x.sign_ctx[sctx], neg);
    x.sig |= 1ull << k;
    *f = static_cast<uint16_t>((*f & ~kNeg) | kSig | (neg ? kNeg : 0));
    mark_neighbours(f, x.stride);
    if (x.child) mark_children(x.child, x.child_stride, k);
    x.value[k] = x.mid;
    x.known[k] = static_cast<uint8_t>(x.p);
    if constexpr (Side::kEncode) {
      const double u = x.absu[k];
      x.err += (u - x.r1) * (u - x.r1) - u * u;
    }
  }

  // The parent mask of a block (Block::parent_sig).
  uint64_t parent_mask(const BandCodingState& s, int block) const {
    if (s.parent < 0) return 0;
    const BandCodingState::BlockPlace& pl = s.place[block];
    return upsample_quadrant(bands_[s.parent].sig[pl.parent_block], pl.by & 1, pl.bx & 1);
  }

  [[gnu::noinline]] void propagation_block(Cursor& cursor, double& error, BandCodingState& s, int p, int block,
                                           uint64_t cand) {
    Cursor c = cursor;
    Cold x = cold_of(s, block, p, error);
    uint16_t* const f0 = x.f0;
    const int32_t* const offset = s.flag_offset.data();
    const uint64_t valid = s.valid[block], sig0 = x.sig;
    [[maybe_unused]] const uint64_t above =
        Side::kEncode ? above_plane(s.top.data() + static_cast<size_t>(block) * 64, p) : 0;
    Model* const ctx = &ctx_.sig[s.cls][0][0];
    uint64_t visited = cand;
    if constexpr (Side::kEncode) {
      // The encoder knows the bits: the candidates before the next one that
      // becomes significant (the lowest of cand & above) are zeros, coded
      // with no test of the bit; then that one; the same symbols in the same
      // order as the decoder's loop below.
      while (cand) {
        const uint64_t ones = cand & above;
        uint64_t zeros = cand & ((ones & (0 - ones)) - 1);  // all of cand when ones == 0
        cand ^= zeros;
        for (; zeros; zeros &= zeros - 1) {
          const int k = lowest_bit(zeros);
          Side::bit(c, ctx[sig_context(f0[offset[k]])], 0);
        }
        if (!cand) break;
        const int k = lowest_bit(cand);
        cand &= cand - 1;
        uint16_t* const f = f0 + offset[k];
        Side::bit(c, ctx[sig_context(*f)], 1);
        Cursor t = c;
        became_significant(t, x, f, k);
        c = t;
        const uint64_t add = later_candidates(k, valid, x.sig);
        cand |= add;
        visited |= add;
      }
    } else {
      while (cand) {
        const int k = lowest_bit(cand);
        cand &= cand - 1;  // (cand holds no bit below k)
        uint16_t* const f = f0 + offset[k];
        const int bit = Side::bit(c, ctx[sig_context(*f)], 0);
        if (bit) {
          Cursor t = c;
          became_significant(t, x, f, k);
          c = t;
          const uint64_t add = later_candidates(k, valid, x.sig);
          cand |= add;
          visited |= add;
        }
      }
    }
    if (x.sig != sig0) s.dirty = true;
    s.sig[block] = x.sig;
    s.visited[block] = visited;
    cursor = c;
    error = x.err;
  }

  [[gnu::always_inline]] bool refinement(Cursor& c, double& err, BandCodingState& s, int p, int block) {
    // (The encoder tests no active flag: an inactive block has no significant
    // coefficient, so m is 0; callgrind counted 1.9 k fewer mispredicts of
    // the encoder without it, and 0.03 M more instructions of the decoder.)
    if constexpr (!Side::kEncode)
      if (!s.active[block]) return false;
    const uint64_t m = s.sig[block] & ~s.visited[block];
    if (!m) return false;
    if (packed_) refinement_packed(c, err, s, p, block, m);
    else refinement_block(c, err, s, p, block, m);
    return true;
  }

  // The encoder's error change, summed over the block: a coefficient refined
  // at plane p has known plane p + 1, so its estimate moves from value + 2^p
  // to value + bit 2^p + h (h = 2^(p-1)); with d = |u| - (value + 2^p), whose
  // sign is the bit, the squared error goes from d^2 to (|d| - h)^2, a change
  // of h^2 - 2 h |d|: the block adds n h^2 - 2 h sum |d|.
  [[gnu::noinline]] void refinement_block(Cursor& cursor, double& error, BandCodingState& s, int p, int block,
                                          uint64_t m) {
    Cursor c = cursor;
    const size_t base = static_cast<size_t>(block) * 64;
    uint32_t* const value = s.value.data() + base;
    uint8_t* const known = s.known.data() + base;
    const uint16_t* const f = &s.flags[block_flag_index(s, block)];
    const int32_t* const offset = s.flag_offset.data();
    Model* const ctx = &ctx_.refine[s.cls][0];
    const bool lazy = lazy_;
    const uint32_t mid = 1u << p;
    [[maybe_unused]] const uint32_t* const mag = Side::kEncode ? s.mag.data() + base : nullptr;
    [[maybe_unused]] const double* const absu = Side::kEncode ? s.absu.data() + base : nullptr;
    [[maybe_unused]] const int n = __builtin_popcountll(m);
    double sum_d = 0;
    s.dirty = true;
    for (; m; m &= m - 1) {
      const int k = lowest_bit(m);
      const uint32_t v = value[k];
      const int first = (v >> (p + 1)) == 1 ? 1 : 0;
      int bit = 0;
      if constexpr (Side::kEncode) bit = (mag[k] >> p) & 1;
      if (lazy && !first) {
        bit = Side::raw(c, bit);
      } else {
        const int any = (f[offset[k]] & kNb4) ? 1 : 0;
        bit = Side::bit_select(c, ctx[first * 2 + any], bit);
      }
      if constexpr (Side::kEncode) sum_d += std::fabs(absu[k] - static_cast<double>(v + mid));
      value[k] = v | (static_cast<uint32_t>(bit) << p);
      known[k] = static_cast<uint8_t>(p);
    }
    if constexpr (Side::kEncode) {
      const double h = 0.5 * static_cast<double>(mid);
      error += n * h * h - 2 * h * sum_d;
    }
    cursor = c;
  }

  // Packed refinement: the block's first refinements (adaptive, row-major),
  // then its later ones' bits, 8 coefficients (row-major) to one
  // raw_bits(v, n) with coefficient j's bit as bit j of v. The error change
  // as in refinement_block.
  [[gnu::noinline]] void refinement_packed(Cursor& cursor, double& error, BandCodingState& s, int p, int block,
                                           uint64_t m) {
    Cursor c = cursor;
    const size_t base = static_cast<size_t>(block) * 64;
    uint32_t* const value = s.value.data() + base;
    uint8_t* const known = s.known.data() + base;
    s.dirty = true;
    uint64_t later = m & s.refined[block];
    uint64_t first = m & ~later;
    s.refined[block] |= m;
    // First refinements: the context of coefficient k of the block.
    const uint16_t* const f = first ? &s.flags[block_flag_index(s, block)] : nullptr;
    const int32_t* const offset = s.flag_offset.data();
    Model* const ctx = &ctx_.refine[s.cls][2];
    if constexpr (Side::kEncode) {
      // The state and |d| of the whole block first (refine_kernel_: AVX2
      // where the CPU has it), then the symbols: the first refinements
      // (adaptive, row-major), the later ones' bits 8 to a raw_bits.
      const RefineResult r = refine_kernel_(value, known, s.mag.data() + base, s.absu.data() + base, m, later, p);
      for (; first; first &= first - 1) {
        const int k = lowest_bit(first);
        Side::bit_select(c, ctx[(f[offset[k]] & kNb4) ? 1 : 0], static_cast<int>((r.bits >> k) & 1));
      }
      const int count = __builtin_popcountll(later);
      for (int j = 0; j < count; j += 8)
        Side::raw_bits(c, static_cast<uint32_t>(r.w >> j) & 0xFFu, std::min(8, count - j));
      const double h = 0.5 * static_cast<double>(1u << p);
      error += __builtin_popcountll(m) * h * h - 2 * h * r.sum;
      cursor = c;
      return;
    }
    // The decoder learns the bits: the first refinements one by one, the
    // later ones 8 to a raw_bits.
    for (; first; first &= first - 1) {
      const int k = lowest_bit(first);
      const int bit = Side::bit_select(c, ctx[(f[offset[k]] & kNb4) ? 1 : 0], 0);
      value[k] |= static_cast<uint32_t>(bit) << p;
      known[k] = static_cast<uint8_t>(p);
    }
    while (later) {
      int ks[8];
      int count = 0;
      for (; later && count < 8; later &= later - 1) ks[count++] = lowest_bit(later);
      const uint32_t w = Side::raw_bits(c, 0, count);
      for (int j = 0; j < count; ++j) {
        const int k = ks[j];
        value[k] |= ((w >> j) & 1u) << p;
        known[k] = static_cast<uint8_t>(p);
      }
    }
    cursor = c;
  }

  static size_t block_flag_index(const BandCodingState& s, int block) {
    return static_cast<size_t>(s.place[block].flag);
  }

  int block_context(const BandCodingState& s, int block) const {
    const int by = s.place[block].by, bx = s.place[block].bx, n = s.blocks;
    // (| of the 0/1 flags, not ||: the short circuit's branches on them were mispredicted)
    const uint8_t* const a = s.active.data();
    const int nbr = (bx > 0 ? a[block - 1] : 0) | (bx + 1 < n ? a[block + 1] : 0) | (by > 0 ? a[block - n] : 0) |
                    (by + 1 < n ? a[block + n] : 0);
    int parent = 0;
    if (s.parent >= 0) parent = bands_[s.parent].active[s.place[block].parent_block];
    return nbr * 2 + parent;
  }

  // Encoder: block `block` of s became active; the block contexts that see
  // it (block_context) gain it: its 4 neighbours' "a neighbour is active"
  // (2) and the parent bit (1) of the child band's blocks whose parent it
  // is, (cx, cy) with (min(cx / 2, n - 1), min(cy / 2, n - 1)) = (bx, by)
  // for n blocks per side here: 2 bx, 2 bx + 1 and, in the last column,
  // every child column beyond (rows the same).
  void activate_contexts(BandCodingState& s, int block) {
    const int n = s.blocks, by = s.place[block].by, bx = s.place[block].bx;
    uint8_t* const a = s.block_ctx.data();
    if (bx > 0) a[block - 1] |= 2;
    if (bx + 1 < n) a[block + 1] |= 2;
    if (by > 0) a[block - n] |= 2;
    if (by + 1 < n) a[block + n] |= 2;
    if (s.ctx_child < 0) return;
    BandCodingState& cs = bands_[s.ctx_child];
    const int cn = cs.blocks;
    const int x1 = std::min(bx == n - 1 ? cn - 1 : 2 * bx + 1, cn - 1);
    const int y1 = std::min(by == n - 1 ? cn - 1 : 2 * by + 1, cn - 1);
    for (int y = 2 * by; y <= y1; ++y)
      for (int x = 2 * bx; x <= x1; ++x) cs.block_ctx[static_cast<size_t>(y) * cn + x] |= 1;
  }

  [[gnu::always_inline]] bool cleanup(Cursor& c, double& err, BandCodingState& s, int p, int block) {
    if (!s.active[block]) {
      int bit = 0;
      int ctx = 0;
      if constexpr (Side::kEncode) {
        bit = s.block_top[block] > p;
        ctx = s.block_ctx[block];
        assert(ctx == block_context(s, block));
      } else {
        ctx = block_context(s, block);
      }
      bit = Side::bit(c, ctx_.block[s.cls][ctx], bit);
      if (!bit) return true;
      s.active[block] = 1;
      if constexpr (Side::kEncode) activate_contexts(s, block);
      if (zero_block_) cleanup_quadrants(c, err, s, p, block, s.valid[block], true);
      else cleanup_block(c, err, s, p, block, s.valid[block], true);
      return true;
    }
    const uint64_t m = s.valid[block] & ~s.sig[block] & ~s.visited[block];
    s.visited[block] = 0;
    if (!m) return false;
    if (zero_block_) {
      int bit = 0;
      if constexpr (Side::kEncode) bit = (above_plane(s.top.data() + static_cast<size_t>(block) * 64, p) & m) != 0;
      bit = Side::bit(c, ctx_.any[s.cls][any_context(s, block, m)], bit);
      if (bit) cleanup_quadrants(c, err, s, p, block, m, false);
      return true;
    }
    cleanup_block(c, err, s, p, block, m, false);
    return true;
  }

  // Context of the zero-block symbol of an active block whose cleanup
  // candidates are m: parent block's quadrant has a significant coefficient
  // over m x more than 16 candidates.
  int any_context(const BandCodingState& s, int block, uint64_t m) const {
    int parent = 0;
    if (s.parent >= 0) {
      const BandCodingState::BlockPlace& pl = s.place[block];
      parent = (upsample_quadrant(bands_[s.parent].sig[pl.parent_block], pl.by & 1, pl.bx & 1) & m) != 0;
    }
    return parent * 2 + (__builtin_popcountll(m) > 16 ? 1 : 0);
  }

  // Zero-block cleanup of candidates m, at least one of which becomes
  // significant at plane p: per quadrant with candidates, "something new
  // here" (inferred 1 for the last one when all before were 0), then, where
  // it is 1, its candidates row-major (the last inferred when all before
  // stayed insignificant).
  [[gnu::noinline]] void cleanup_quadrants(Cursor& cursor, double& error, BandCodingState& s, int p, int block,
                                           uint64_t m, bool activated) {
    Cursor c = cursor;
    Cold x = cold_of(s, block, p, error);
    uint16_t* const f0 = x.f0;
    const int32_t* const offset = s.flag_offset.data();
    const uint64_t sig0 = x.sig, parent = parent_mask(s, block);
    [[maybe_unused]] const uint64_t above =
        Side::kEncode ? above_plane(s.top.data() + static_cast<size_t>(block) * 64, p) : 0;
    Model* const ctx = &ctx_.sig[s.cls][0][0];
    Model* const qctx = &ctx_.quad[s.cls][activated ? 2 : 0];
    uint64_t left = m;
    for (int q = 0; q < 4; ++q) {
      uint64_t mq = m & kQuadrant[q];
      if (!mq) continue;
      left &= ~kQuadrant[q];
      int any = 1;
      if (left || x.sig != sig0) {  // otherwise the last quadrant, after none: inferred
        if constexpr (Side::kEncode) any = (above & mq) != 0;
        any = Side::bit(c, qctx[(parent & mq) != 0 ? 1 : 0], any);
      }
      if (!any) continue;
      const int last = highest_bit(mq);
      int found = 0;
      for (; mq; mq &= mq - 1) {
        const int k = lowest_bit(mq);
        uint16_t* const f = f0 + offset[k];
        int bit = 1;
        if (k != last || found) {  // (the last is inferred when all before stayed insignificant)
          if constexpr (Side::kEncode) bit = static_cast<int>((above >> k) & 1);
          bit = Side::bit(c, ctx[sig_context(*f)], bit);
        }
        if (__builtin_expect(bit, 0)) {
          found = 1;
          Cursor t = c;
          became_significant(t, x, f, k);
          c = t;
        }
      }
    }
    s.dirty = true;
    s.sig[block] = x.sig;
    cursor = c;
    error = x.err;
  }

  // activated: the block has just become active (nothing significant or
  // visited in it; at least one coefficient becomes significant, so the last
  // is inferred when all others stayed insignificant).
  [[gnu::noinline]] void cleanup_block(Cursor& cursor, double& error, BandCodingState& s, int p, int block,
                                       uint64_t m, bool activated) {
    Cursor c = cursor;
    double err = error;
    Block b = block_of(s, block, p);
    const uint64_t sig0 = b.sig;
    if (activated) {
      const int last = highest_bit(m);
      int found = 0;
      for (; m; m &= m - 1) {
        const int k = lowest_bit(m);
        found |= code_significance(c, err, b, k, p, (k == last && !found) ? 1 : -1);
      }
    } else {
      for (; m; m &= m - 1) code_significance<true>(c, err, b, lowest_bit(m), p);
    }
    if (b.sig != sig0) s.dirty = true;
    s.sig[block] = b.sig;
    cursor = c;
    error = err;
  }

  const CodedLayout& layout_;
  std::vector<BandCodingState> bands_;
  CodingContexts<Model> ctx_;
  StepPosition pos_;
  bool lazy_ = false;
  bool zero_block_ = false;
  bool packed_ = false;
  RefineKernel refine_kernel_ = refine_kernel();  // encoder
  uint64_t total_blocks_ = 0;
  uint64_t total_steps_ = 0;
  uint64_t steps_done_ = 0;
  double error_sum_ = 0;
};

}  // namespace fwvr::coding
