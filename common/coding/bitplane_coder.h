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
// Contexts (adaptive, common/coding/range_coder.h), per band class (0 the
// approximation, 1..3 the details D1..D3):
//   significance: 27 neighbourhood states (h = #significant W/E 0..2,
//     v = #N/S 0..2, d = #diagonal clamped to 0..2) x parent significant
//     (the coefficient (r/2, c/2) of the same kind one level coarser; none
//     for the approximation and level J);
//   sign: the states of the W and N neighbours (insignificant, +, -);
//   refinement: first refinement or later x any significant neighbour;
//   block: any 4-neighbour block active x parent block active.

#include <algorithm>
#include <cassert>
#include <cstdint>
#include <vector>

#include "common/coding/coded_layout.h"
#include "common/coding/range_coder.h"

namespace fwvr::coding {

struct EncoderSide {
  static constexpr bool kEncode = true;
  RangeEncoder* coder = nullptr;
  int bit(AdaptiveBit& m, int b) { coder->encode(m, b); return b; }
};

struct DecoderSide {
  static constexpr bool kEncode = false;
  RangeDecoder* coder = nullptr;
  int bit(AdaptiveBit& m, int) { return coder->decode(m); }
};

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
  bool dirty = false;             // changed since the decoder last took it
  std::vector<uint8_t> flags;     // (L+2)^2: kSig, kNeg, kVisited
  std::vector<uint32_t> value;    // L^2: known bits of q
  std::vector<uint8_t> known;     // L^2: lowest known plane
  std::vector<uint8_t> active;    // blocks^2
  std::vector<uint8_t> nsig;      // blocks^2: significant coefficients in the block
  std::vector<uint8_t> full;      // blocks^2: every coefficient was significant when a plane began
  // Encoder only:
  std::vector<uint32_t> mag;      // L^2: q
  std::vector<float> absu;        // L^2: |u|
  std::vector<uint8_t> block_top; // blocks^2: floor(log2(max q)) + 1 over the block (0: all zero)

  size_t flag_index(int r, int c) const { return static_cast<size_t>(r + 1) * stride + (c + 1); }
};

inline constexpr uint8_t kSig = 1, kNeg = 2, kVisited = 4;

struct CodingContexts {
  AdaptiveBit sig[4][2][27];
  AdaptiveBit sign[4][9];
  AdaptiveBit refine[4][4];
  AdaptiveBit block[4][4];
};

template <class Side>
class BitplaneCoder {
 public:
  explicit BitplaneCoder(const CodedLayout& layout) : layout_(layout) {
    const int nb = static_cast<int>(layout.bands.size());
    bands_.resize(nb);
    for (int b = 0; b < nb; ++b) {
      BandCodingState& s = bands_[b];
      const CodedBandInfo& info = layout.bands[b];
      s.size = info.size;
      s.stride = info.size + 2;
      s.blocks = layout.blocks_per_side(b);
      s.cls = static_cast<int>(info.kind);
      // Parent: same kind, one level coarser (detail bands below level J).
      if (info.kind != BandKind::kApproximation && info.level < layout.levels) s.parent = b - 3;
      const size_t n = static_cast<size_t>(info.size) * info.size;
      s.flags.assign(static_cast<size_t>(s.stride) * s.stride, 0);
      s.value.assign(n, 0);
      s.known.assign(n, 0);
      s.active.assign(static_cast<size_t>(s.blocks) * s.blocks, 0);
      s.nsig.assign(s.active.size(), 0);
      s.full.assign(s.active.size(), 0);
    }
    total_blocks_ = layout.total_blocks();
    total_steps_ = layout.total_steps();
    if (layout.planes > 0) pos_.plane = layout.planes - 1;
  }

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
    BandCodingState& s = bands_[pos_.band];
    switch (pos_.pass) {
      case 0: propagation(s, pos_.plane, pos_.block); break;
      case 1: refinement(s, pos_.plane, pos_.block); break;
      default: cleanup(s, pos_.plane, pos_.block); break;
    }
    ++steps_done_;
    advance();
  }

 private:
  void advance() {
    const BandCodingState& s = bands_[pos_.band];
    if (++pos_.block < s.blocks * s.blocks) return;
    pos_.block = 0;
    if (++pos_.band < static_cast<int>(bands_.size())) return;
    pos_.band = 0;
    if (++pos_.pass < 3) return;
    pos_.pass = 0;
    --pos_.plane;
  }

  static int neighbourhood(const uint8_t* f, int stride) {
    const int h = (f[-1] & kSig) + (f[1] & kSig);
    const int v = (f[-stride] & kSig) + (f[stride] & kSig);
    const int d = (f[-stride - 1] & kSig) + (f[-stride + 1] & kSig) + (f[stride - 1] & kSig) + (f[stride + 1] & kSig);
    return h * 9 + v * 3 + std::min(d, 2);
  }

  static int sign_state(uint8_t f) { return (f & kSig) ? 1 + ((f & kNeg) ? 1 : 0) : 0; }

  int parent_sig(const BandCodingState& s, int r, int c) const {
    if (s.parent < 0) return 0;
    const BandCodingState& p = bands_[s.parent];
    return p.flags[p.flag_index(r >> 1, c >> 1)] & kSig;
  }

  // Significance of coefficient (r, c) at plane p, with its sign if 1.
  // forced >= 0: the bit is known (inferred) and not coded.
  int code_significance(BandCodingState& s, int r, int c, int p, int forced = -1) {
    const size_t fi = s.flag_index(r, c);
    uint8_t* f = &s.flags[fi];
    const size_t i = static_cast<size_t>(r) * s.size + c;
    int bit = 0;
    if constexpr (Side::kEncode) bit = (s.mag[i] >> p) != 0;
    if (forced >= 0) {
      bit = forced;
    } else {
      const int ctx = neighbourhood(f, s.stride);
      bit = side.bit(ctx_.sig[s.cls][parent_sig(s, r, c)][ctx], bit);
    }
    if (!bit) return 0;
    const int sctx = sign_state(f[-1]) * 3 + sign_state(f[-s.stride]);
    int neg = 0;
    if constexpr (Side::kEncode) neg = (s.flags[fi] & kNeg) ? 1 : 0;  // the encoder pre-sets kNeg
    neg = side.bit(ctx_.sign[s.cls][sctx], neg);
    *f = static_cast<uint8_t>((*f & ~kNeg) | kSig | (neg ? kNeg : 0));
    s.value[i] = 1u << p;
    s.known[i] = static_cast<uint8_t>(p);
    s.dirty = true;
    ++s.nsig[static_cast<size_t>(r / kBlockSide) * s.blocks + c / kBlockSide];
    if constexpr (Side::kEncode) {
      const double u = s.absu[i], r1 = 1.5 * static_cast<double>(1u << p);
      error_sum_ += (u - r1) * (u - r1) - u * u;
    }
    return 1;
  }

  void block_bounds(const BandCodingState& s, int block, int& r0, int& r1, int& c0, int& c1) const {
    const int by = block / s.blocks, bx = block % s.blocks;
    r0 = by * kBlockSide;
    c0 = bx * kBlockSide;
    r1 = std::min(r0 + kBlockSide, s.size);
    c1 = std::min(c0 + kBlockSide, s.size);
  }

  void propagation(BandCodingState& s, int p, int block) {
    if (!s.active[block] || s.full[block]) return;
    int r0, r1, c0, c1;
    block_bounds(s, block, r0, r1, c0, c1);
    if (s.nsig[block] == (r1 - r0) * (c1 - c0)) {
      // Every coefficient significant (and none visited): passes 0 and 2 have nothing to code from now on.
      s.full[block] = 1;
      return;
    }
    const int st = s.stride;
    for (int r = r0; r < r1; ++r)
      for (int c = c0; c < c1; ++c) {
        uint8_t* f = &s.flags[s.flag_index(r, c)];
        if (*f & kSig) continue;
        const bool any = (f[-1] | f[1] | f[-st] | f[st] | f[-st - 1] | f[-st + 1] | f[st - 1] | f[st + 1]) & kSig;
        if (!any) continue;
        *f |= kVisited;
        code_significance(s, r, c, p);
      }
  }

  void refinement(BandCodingState& s, int p, int block) {
    if (!s.active[block]) return;
    int r0, r1, c0, c1;
    block_bounds(s, block, r0, r1, c0, c1);
    const int st = s.stride;
    for (int r = r0; r < r1; ++r)
      for (int c = c0; c < c1; ++c) {
        const uint8_t* f = &s.flags[s.flag_index(r, c)];
        const size_t i = static_cast<size_t>(r) * s.size + c;
        if (!(*f & kSig) || s.known[i] <= p) continue;
        const int first = (s.value[i] >> (p + 1)) == 1 ? 1 : 0;
        const int any = ((f[-1] | f[1] | f[-st] | f[st]) & kSig) ? 1 : 0;
        int bit = 0;
        if constexpr (Side::kEncode) bit = (s.mag[i] >> p) & 1;
        bit = side.bit(ctx_.refine[s.cls][first * 2 + any], bit);
        if constexpr (Side::kEncode) {
          const double u = s.absu[i];
          const double before = s.value[i] + 0.5 * static_cast<double>(1u << s.known[i]);
          const double after = (s.value[i] | (static_cast<uint32_t>(bit) << p)) + 0.5 * static_cast<double>(1u << p);
          error_sum_ += (u - after) * (u - after) - (u - before) * (u - before);
        }
        s.value[i] |= static_cast<uint32_t>(bit) << p;
        s.known[i] = static_cast<uint8_t>(p);
        s.dirty = true;
      }
  }

  int block_context(const BandCodingState& s, int block) const {
    const int by = block / s.blocks, bx = block % s.blocks, n = s.blocks;
    const bool nbr = (bx > 0 && s.active[block - 1]) || (bx + 1 < n && s.active[block + 1]) ||
                     (by > 0 && s.active[block - n]) || (by + 1 < n && s.active[block + n]);
    int parent = 0;
    if (s.parent >= 0) {
      const BandCodingState& ps = bands_[s.parent];
      const int px = std::min(bx >> 1, ps.blocks - 1), py = std::min(by >> 1, ps.blocks - 1);
      parent = ps.active[static_cast<size_t>(py) * ps.blocks + px];
    }
    return (nbr ? 2 : 0) + parent;
  }

  void cleanup(BandCodingState& s, int p, int block) {
    int r0, r1, c0, c1;
    block_bounds(s, block, r0, r1, c0, c1);
    if (!s.active[block]) {
      int bit = 0;
      if constexpr (Side::kEncode) bit = s.block_top[block] > p;
      bit = side.bit(ctx_.block[s.cls][block_context(s, block)], bit);
      if (!bit) return;
      s.active[block] = 1;
      // No coefficient of the block is significant or visited; at least one becomes significant.
      int found = 0;
      for (int r = r0; r < r1; ++r)
        for (int c = c0; c < c1; ++c) {
          const bool last = r == r1 - 1 && c == c1 - 1;
          found |= code_significance(s, r, c, p, (last && !found) ? 1 : -1);
        }
      return;
    }
    if (s.full[block]) return;
    for (int r = r0; r < r1; ++r)
      for (int c = c0; c < c1; ++c) {
        uint8_t& f = s.flags[s.flag_index(r, c)];
        if (f & kVisited) {
          f = static_cast<uint8_t>(f & ~kVisited);
          continue;
        }
        if (f & kSig) continue;
        code_significance(s, r, c, p);
      }
  }

  const CodedLayout& layout_;
  std::vector<BandCodingState> bands_;
  CodingContexts ctx_;
  StepPosition pos_;
  uint64_t total_blocks_ = 0;
  uint64_t total_steps_ = 0;
  uint64_t steps_done_ = 0;
  double error_sum_ = 0;
};

}  // namespace fwvr::coding
