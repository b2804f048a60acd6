#pragma once
// Adaptive binary range coder (the LZMA construction: 32-bit range, 64-bit
// low with a one-byte carry cache), shared by the server's band encoder and
// the client's band decoder. docs/coding.md says why this one and not the
// MQ coder, with numbers.
//
// Arithmetic. A probability p = P(bit = 0) is held in 16 bits, 1 <= p <= 65535
// (units of 2^-16). One coding step splits the range at
//   bound = (range >> 16) * p,
// bit 0 keeps [low, low + bound), bit 1 keeps [low + bound, low + range). While
// range < 2^24 both sides shift one byte ("normalisation"): the encoder emits
// a byte (through the carry cache), the decoder pulls one. So after n
// normalisations the decoder has read exactly 4 + n stream bytes, and the
// encoder knows n: that is how each packet can say "decode up to step K" and
// the decoder can stop there with no flush (docs/coding.md, "Packets").
//
// Model. AdaptiveBit mixes two estimators of P(0), one fast (shift 4, about 16
// symbols of memory) and one slow (shift 7, about 128), and codes with their
// mean; both stay inside [15, 65521] and [127, 65409] by construction of the
// update, so the coded p is in [71, 65465] and never 0 or 2^16. SingleBit
// (layout option "one estimator") is one estimator of shift 5, inside
// [31, 65505]: half the update, for 0.06-0.1 % more bytes on the profile
// view (docs/coding.md). ConfigurableBit is either, chosen per model at run
// time (the same arithmetic, the shifts in the model), for a side that must
// read every form (the decoder).
//
// Raw ("bypass") bits. encode_raw / decode_raw code one bit at P(0) = 1/2
// exactly, without a model: the range is halved (range >>= 1, bit 1 keeps the
// upper half) and renormalised as above, so the byte accounting is the same
// (JPEG 2000's "lazy" mode, LZMA's direct bits). One bit costs exactly one bit
// of range, and no multiply or model update.
//
// Stream format. The LZMA encoder's first output byte is always 0 (the empty
// cache); it is not stored. The stream ends with the 4 bytes of the final
// flush, so a stream of n normalisations is 4 + n bytes long, and the decoder
// reads exactly all of it.

#include <algorithm>
#include <cassert>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace fwvr::coding {

struct AdaptiveBit {
  uint16_t fast = 32768;
  uint16_t slow = 32768;
  [[gnu::always_inline]] uint32_t p0() const { return (static_cast<uint32_t>(fast) + slow) >> 1; }
  // Both outcomes computed, one kept (a select, not a branch on the bit).
  [[gnu::always_inline]] void update(int bit) {
    const uint16_t f1 = static_cast<uint16_t>(fast - (fast >> 4));
    const uint16_t s1 = static_cast<uint16_t>(slow - (slow >> 7));
    const uint16_t f0 = static_cast<uint16_t>(fast + ((65536u - fast) >> 4));
    const uint16_t s0 = static_cast<uint16_t>(slow + ((65536u - slow) >> 7));
    fast = bit ? f1 : f0;
    slow = bit ? s1 : s0;
  }
  [[gnu::always_inline]] void update_masked(uint32_t mask) {
    const uint32_t f1 = fast - (fast >> 4), f0 = fast + ((65536u - fast) >> 4);
    const uint32_t s1 = slow - (slow >> 7), s0 = slow + ((65536u - slow) >> 7);
    fast = static_cast<uint16_t>(f0 ^ ((f1 ^ f0) & mask));
    slow = static_cast<uint16_t>(s0 ^ ((s1 ^ s0) & mask));
  }
  // The same update for a bit known to be 0 / 1 (the encoder's branches).
  [[gnu::always_inline]] void update0() {
    fast = static_cast<uint16_t>(fast + ((65536u - fast) >> 4));
    slow = static_cast<uint16_t>(slow + ((65536u - slow) >> 7));
  }
  [[gnu::always_inline]] void update1() {
    fast = static_cast<uint16_t>(fast - (fast >> 4));
    slow = static_cast<uint16_t>(slow - (slow >> 7));
  }
};

struct SingleBit {
  static constexpr int kShift = 5;
  uint16_t p = 32768;
  [[gnu::always_inline]] uint32_t p0() const { return p; }
  [[gnu::always_inline]] void update(int bit) {
    const uint16_t p1 = static_cast<uint16_t>(p - (p >> kShift));
    const uint16_t q0 = static_cast<uint16_t>(p + ((65536u - p) >> kShift));
    p = bit ? p1 : q0;
  }
  [[gnu::always_inline]] void update0() { p = static_cast<uint16_t>(p + ((65536u - p) >> kShift)); }
  [[gnu::always_inline]] void update_masked(uint32_t mask) {
    const uint32_t p1 = p - (p >> kShift), q0 = p + ((65536u - p) >> kShift);
    p = static_cast<uint16_t>(q0 ^ ((p1 ^ q0) & mask));
  }
  [[gnu::always_inline]] void update1() { p = static_cast<uint16_t>(p - (p >> kShift)); }
};

// AdaptiveBit (shifts 4 and 7) or SingleBit (both shifts 5: the two
// estimators stay equal, so their mean is the single one) by configure().
struct ConfigurableBit {
  uint16_t fast = 32768;
  uint16_t slow = 32768;
  uint8_t fast_shift = 4;
  uint8_t slow_shift = 7;
  void configure(bool single) {
    fast_shift = single ? SingleBit::kShift : 4;
    slow_shift = single ? SingleBit::kShift : 7;
  }
  [[gnu::always_inline]] uint32_t p0() const { return (static_cast<uint32_t>(fast) + slow) >> 1; }
  [[gnu::always_inline]] void update(int bit) {
    const uint16_t f1 = static_cast<uint16_t>(fast - (fast >> fast_shift));
    const uint16_t s1 = static_cast<uint16_t>(slow - (slow >> slow_shift));
    const uint16_t f0 = static_cast<uint16_t>(fast + ((65536u - fast) >> fast_shift));
    const uint16_t s0 = static_cast<uint16_t>(slow + ((65536u - slow) >> slow_shift));
    fast = bit ? f1 : f0;
    slow = bit ? s1 : s0;
  }
  [[gnu::always_inline]] void update_masked(uint32_t mask) {
    const uint32_t f1 = fast - (fast >> fast_shift), f0 = fast + ((65536u - fast) >> fast_shift);
    const uint32_t s1 = slow - (slow >> slow_shift), s0 = slow + ((65536u - slow) >> slow_shift);
    fast = static_cast<uint16_t>(f0 ^ ((f1 ^ f0) & mask));
    slow = static_cast<uint16_t>(s0 ^ ((s1 ^ s0) & mask));
  }
  [[gnu::always_inline]] void update0() {
    fast = static_cast<uint16_t>(fast + ((65536u - fast) >> fast_shift));
    slow = static_cast<uint16_t>(slow + ((65536u - slow) >> slow_shift));
  }
  [[gnu::always_inline]] void update1() {
    fast = static_cast<uint16_t>(fast - (fast >> fast_shift));
    slow = static_cast<uint16_t>(slow - (slow >> slow_shift));
  }
};

// Cursors. The hot part of either side's state (range and low or code) is
// a Cursor, with a pointer to the coder for the rest (the byte output and
// its carry cache, the input buffer), which only a renormalisation touches.
// The bit-plane coder's passes copy the cursor into a local for the length
// of a block's symbols (cursor() ... commit()) so that the compiler keeps
// range and low in registers: held in the coder object, every store of the
// passes through a uint8_t pointer (which may alias anything) forced a
// reload and a store of both per symbol, and a cursor holding the cold
// fields too took four more registers from the loops. encode() / decode() on
// the coder objects themselves do the same through a temporary cursor.
class RangeEncoder {
 public:
  class Cursor {
   public:
    // A branch on the bit: for a bit its caller branches on right after
    // (a significance bit), whose misprediction that branch would take anyway.
    template <class Model>
    [[gnu::always_inline]] void encode(Model& model, int bit) {
      const uint32_t bound = (range_ >> 16) * model.p0();
      if (bit) {
        low_ += bound;
        range_ -= bound;
        model.update1();
      } else {
        range_ = bound;
        model.update0();
      }
      normalise();
    }

    // The same coding step without a branch on the bit (both outcomes and a
    // mask select: bit 1 low += bound, range -= bound; bit 0 range = bound),
    // for a bit close to P = 1/2 that nothing branches on after (a sign, a
    // first refinement): more instructions, fewer mispredictions.
    template <class Model>
    [[gnu::always_inline]] void encode_select(Model& model, int bit) {
      const uint32_t bound = (range_ >> 16) * model.p0();
      const uint32_t mask = 0u - static_cast<uint32_t>(bit);
      low_ += bound & mask;
      range_ = bound + ((range_ - 2 * bound) & mask);
      model.update_masked(mask);
      normalise();
    }

    [[gnu::always_inline]] void normalise() {
      while (range_ < (1u << 24)) {
        range_ <<= 8;
        low_ = enc_->shift_out(low_);
      }
    }

    [[gnu::always_inline]] void encode_raw(int bit) {
      range_ >>= 1;
      low_ += range_ & (0u - static_cast<uint32_t>(bit));
      if (range_ < (1u << 24)) {  // range >= 2^23 here: one byte at most
        range_ <<= 8;
        low_ = enc_->shift_out(low_);
      }
    }

    // n raw bits at once, 1 <= n <= 8: v < 2^n is coded at P = 2^-n each by
    // range >>= n, low += range v (the range is split into 2^n equal parts);
    // range >= 2^16 after it, so one normalisation at most. Not the same
    // bytes as n calls of encode_raw (their halvings round at every bit).
    [[gnu::always_inline]] void encode_raw_bits(uint32_t v, int n) {
      range_ >>= n;
      low_ += static_cast<uint64_t>(range_) * v;
      if (range_ < (1u << 24)) {
        range_ <<= 8;
        low_ = enc_->shift_out(low_);
      }
    }

    uint64_t decoder_position() const { return enc_->decoder_position(); }
    // The bit-plane coder's run() reports these two (RangeDecoder::Cursor too).
    uint64_t position() const { return decoder_position(); }
    uint64_t final_bytes() const { return enc_->final_bytes(); }

   private:
    friend class RangeEncoder;
    uint64_t low_ = 0;
    uint32_t range_ = 0xFFFFFFFFu;
    RangeEncoder* enc_ = nullptr;
  };

  RangeEncoder() = default;
  RangeEncoder(const RangeEncoder&) = delete;  // (a cursor points to it)
  RangeEncoder& operator=(const RangeEncoder&) = delete;

  // The state, for a loop that codes many symbols; commit() puts it back.
  // Nothing may be coded through the encoder itself in between.
  Cursor cursor() {
    Cursor c;
    c.low_ = low_;
    c.range_ = range_;
    c.enc_ = this;
    return c;
  }
  void commit(const Cursor& c) {
    low_ = c.low_;
    range_ = c.range_;
  }

  template <class Model>
  void encode(Model& model, int bit) {
    Cursor c = cursor();
    c.encode(model, bit);
    commit(c);
  }

  void encode_raw(int bit) {
    Cursor c = cursor();
    c.encode_raw(bit);
    commit(c);
  }

  void encode_raw_bits(uint32_t v, int n) {
    Cursor c = cursor();
    c.encode_raw_bits(v, n);
    commit(c);
  }

  // Bytes the decoder has read after everything encoded so far: 4 + n.
  uint64_t decoder_position() const { return 4 + normalisations_; }
  // Bytes of out() that can no longer change (a later carry reaches only the
  // cached byte and the run of 0xFF bytes behind it, which are not in out() yet).
  size_t final_bytes() const { return out_.size(); }
  const std::vector<uint8_t>& out() const { return out_; }
  // Capacity for the stream's bytes (no reallocation up to n).
  void reserve(size_t n) { out_.reserve(n); }

  // Emits the last 4 bytes; nothing may be encoded afterwards.
  void flush() {
    for (int i = 0; i < 5; ++i) shift_low(low_);
  }

 private:
  // One normalisation: a byte out through the carry cache, counted. Out of
  // line (about one call per 8 bits of output): inlined into the passes'
  // loops, its byte output and the vector's growth took the registers that
  // the loops' pointers need, and they were spilled to the stack per symbol.
  [[gnu::noinline]] uint64_t shift_out(uint64_t low) {
    shift_low(low);
    ++normalisations_;
    return low;
  }

  [[gnu::always_inline]] void shift_low(uint64_t& low) {
    if (static_cast<uint32_t>(low) < 0xFF000000u || (low >> 32) != 0) {
      const uint8_t carry = static_cast<uint8_t>(low >> 32);
      uint8_t temp = cache_;
      do {
        if (started_) out_.push_back(static_cast<uint8_t>(temp + carry));
        else assert(temp + carry == 0);  // the LZMA leading zero, never stored
        started_ = true;
        temp = 0xFF;
      } while (--cache_size_ != 0);
      cache_ = static_cast<uint8_t>(low >> 24);
    }
    ++cache_size_;
    low = (low & 0x00FFFFFFu) << 8;
  }

  uint64_t low_ = 0;
  uint32_t range_ = 0xFFFFFFFFu;
  uint8_t cache_ = 0;
  bool started_ = false;
  uint64_t cache_size_ = 1;
  uint64_t normalisations_ = 0;
  std::vector<uint8_t> out_;
};

// Decoder over a byte buffer that may grow between calls (append()). Reading
// past the bytes held does not read memory: it yields 0 and sets overrun(),
// which the caller checks after a step it was told is decodable (a hostile
// packet that claims more steps than its bytes hold).
class RangeDecoder {
 public:
  class Cursor {
   public:
    template <class Model>
    [[gnu::always_inline]] int decode(Model& model) {
      const uint32_t bound = (range_ >> 16) * model.p0();
      const int bit = code_ >= bound ? 1 : 0;
      code_ -= bound & (0u - static_cast<uint32_t>(bit));
      range_ = bit ? range_ - bound : bound;
      model.update(bit);
      while (range_ < (1u << 24)) {
        range_ <<= 8;
        code_ = (code_ << 8) | dec_->next_byte();
      }
      return bit;
    }

    [[gnu::always_inline]] int decode_raw() {
      range_ >>= 1;
      const uint32_t bit = code_ >= range_ ? 1u : 0u;
      code_ -= range_ & (0u - bit);
      if (range_ < (1u << 24)) {
        range_ <<= 8;
        code_ = (code_ << 8) | dec_->next_byte();
      }
      return static_cast<int>(bit);
    }

    // encode_raw_bits' inverse: v = code / range (range >= 2^16, so never a
    // division by 0), at most 2^n - 1 (only a corrupt stream gives more).
    [[gnu::always_inline]] uint32_t decode_raw_bits(int n) {
      range_ >>= n;
      const uint32_t v = std::min(code_ / range_, (1u << n) - 1);
      code_ -= v * range_;
      if (range_ < (1u << 24)) {
        range_ <<= 8;
        code_ = (code_ << 8) | dec_->next_byte();
      }
      return v;
    }

    // Bytes read (more than held after an overrun), and 0 (see RangeEncoder::Cursor).
    uint64_t position() const { return dec_->position(); }
    uint64_t final_bytes() const { return 0; }

   private:
    friend class RangeDecoder;
    uint32_t range_ = 0xFFFFFFFFu;
    uint32_t code_ = 0;
    RangeDecoder* dec_ = nullptr;
  };

  RangeDecoder() = default;
  RangeDecoder(const RangeDecoder&) = delete;  // (a cursor points to it)
  RangeDecoder& operator=(const RangeDecoder&) = delete;

  // Needs the first 4 bytes of the stream (the initial code value).
  bool started() const { return started_; }
  void append(std::span<const uint8_t> bytes) { buf_.insert(buf_.end(), bytes.begin(), bytes.end()); }
  size_t bytes_held() const { return buf_.size(); }
  uint64_t position() const { return pos_; }
  bool overrun() const { return overrun_; }

  // Reads the initial 4 bytes (returns false, reading nothing, while fewer are held).
  bool start() {
    if (started_) return true;
    if (buf_.size() < 4) return false;
    for (int i = 0; i < 4; ++i) code_ = (code_ << 8) | next_byte();
    started_ = true;
    return true;
  }

  // The state, for a loop; commit() puts it back. Nothing may be appended or
  // decoded through the decoder itself in between.
  Cursor cursor() {
    Cursor c;
    c.range_ = range_;
    c.code_ = code_;
    c.dec_ = this;
    return c;
  }
  void commit(const Cursor& c) {
    range_ = c.range_;
    code_ = c.code_;
  }

  template <class Model>
  int decode(Model& model) {
    Cursor c = cursor();
    const int bit = c.decode(model);
    commit(c);
    return bit;
  }

  int decode_raw() {
    Cursor c = cursor();
    const int bit = c.decode_raw();
    commit(c);
    return bit;
  }

  uint32_t decode_raw_bits(int n) {
    Cursor c = cursor();
    const uint32_t v = c.decode_raw_bits(n);
    commit(c);
    return v;
  }

 private:
  [[gnu::always_inline]] uint32_t next_byte() {
    if (pos_ < buf_.size()) return buf_[pos_++];
    overrun_ = true;
    ++pos_;
    return 0;
  }

  std::vector<uint8_t> buf_;
  uint64_t pos_ = 0;
  uint32_t range_ = 0xFFFFFFFFu;
  uint32_t code_ = 0;
  bool started_ = false;
  bool overrun_ = false;
};

}  // namespace fwvr::coding
