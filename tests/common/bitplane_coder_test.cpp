#include <catch2/catch.hpp>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "common/coding/bitplane_coder.h"
#include "common/coding/coded_layout.h"

using namespace fwvr;
using namespace fwvr::coding;

namespace {

// A layout of M = 48, J = 2 unless given (bands of 12 and 24: blocks of 8 x 8 and the
// 4-wide partial blocks at the right and bottom edges), with magnitudes
// drawn like wavelet coefficients: most zero, the rest geometric in size,
// a few large ones clustered in the approximation.
struct RandomBands {
  CodedLayout layout;
  std::vector<std::vector<uint32_t>> q;
  std::vector<std::vector<uint8_t>> neg;
};

// The coder options of a layout (CodedLayout): every combination the byte form allows.
struct Options {
  bool lazy = false, zero_block = false, packed = false, one_estimator = false;
};
constexpr Options kAllOptions[] = {{false, false, false, false}, {true, false, false, false},
                                   {false, true, false, false},  {true, true, false, false},
                                   {true, false, true, false},   {true, true, true, false},
                                   {false, false, false, true},  {true, true, true, true}};

RandomBands random_bands(unsigned seed, Options o, int M = 48, int J = 2) {
  RandomBands r;
  CodedLayout& l = r.layout;
  l.wavelet = Wavelet::kHaar;
  l.size = M;
  l.levels = J;
  l.finest_level = 1;
  l.delta = 1.f;
  l.image_range = 1.f;
  l.lazy_refinement = o.lazy;
  l.zero_block = o.zero_block;
  l.packed_refinement = o.packed;
  l.one_estimator = o.one_estimator;
  l.bands = coded_band_order(M, J, 1);
  for (CodedBandInfo& b : l.bands) b.step = 1.f;
  std::mt19937 rng(seed);
  uint32_t all = 0;
  for (size_t b = 0; b < l.bands.size(); ++b) {
    const int L = l.bands[b].size;
    std::vector<uint32_t> q(static_cast<size_t>(L) * L);
    std::vector<uint8_t> neg(q.size());
    for (size_t i = 0; i < q.size(); ++i) {
      const int planes = b == 0 ? 10 + static_cast<int>(rng() % 4) : (rng() % 3 == 0 ? 0 : static_cast<int>(rng() % 8));
      q[i] = planes == 0 ? 0 : (1u << (planes - 1)) | (static_cast<uint32_t>(rng()) & ((1u << (planes - 1)) - 1));
      neg[i] = static_cast<uint8_t>(rng() & 1);
      all |= q[i];
    }
    r.q.push_back(std::move(q));
    r.neg.push_back(std::move(neg));
  }
  l.planes = std::bit_width(all);
  return r;
}

// The encoder's state as band_encoder.cpp fills it: q, |u| (here q + 0.5),
// the sign flags (every flag of the band stored), each block's top plane.
template <class Model>
void fill(BitplaneCoder<EncoderSide, Model>& coder, const RandomBands& r) {
  for (size_t b = 0; b < r.q.size(); ++b) {
    BandCodingState& s = coder.bands()[b];
    // Block-major (BandCodingState::coef_index); the entries outside the band stay 0.
    s.mag.assign(static_cast<size_t>(s.blocks) * s.blocks * 64, 0);
    s.absu.assign(s.mag.size(), 0.0);
    s.top.assign(s.mag.size(), 0);
    s.block_top.assign(static_cast<size_t>(s.blocks) * s.blocks, 0);
    for (int row = 0; row < s.size; ++row)
      for (int c = 0; c < s.size; ++c) {
        const size_t i = static_cast<size_t>(row) * s.size + c;
        const size_t j = s.coef_index(row, c);
        s.mag[j] = r.q[b][i];
        s.absu[j] = static_cast<float>(s.mag[j]) + 0.5f;
        s.top[j] = static_cast<uint8_t>(std::bit_width(s.mag[j]));
        s.flags[s.flag_index(row, c)] = r.neg[b][i] ? kNeg : 0;  // the whole flag, as the quantiser stores it
        uint8_t& t = s.block_top[static_cast<size_t>(row / kBlockSide) * s.blocks + c / kBlockSide];
        t = std::max<uint8_t>(t, static_cast<uint8_t>(std::bit_width(s.mag[j])));
      }
  }
}

template <class A, class B>
void require_same_state(const BitplaneCoder<A>& a, const BitplaneCoder<B>& b) {
  for (size_t k = 0; k < a.bands().size(); ++k) {
    const BandCodingState& x = a.bands()[k];
    const BandCodingState& y = b.bands()[k];
    REQUIRE(x.value == y.value);
    REQUIRE(x.known == y.known);
    REQUIRE(x.sig == y.sig);
    REQUIRE(x.active == y.active);
    // Significance and the neighbour bits (the encoder pre-sets kNeg on every negative coefficient).
    for (size_t i = 0; i < x.flags.size(); ++i) REQUIRE((x.flags[i] & ~kNeg) == (y.flags[i] & ~kNeg));
  }
}

template <class Model = ConfigurableBit>
std::vector<uint8_t> encode_all(const RandomBands& r) {
  RangeEncoder enc;
  BitplaneCoder<EncoderSide, Model> coder(r.layout);
  coder.side.coder = &enc;
  fill(coder, r);
  while (!coder.finished()) coder.code_step();
  enc.flush();
  return enc.out();
}

}  // namespace

TEST_CASE("bit-plane coder: encoder and decoder hold the same state after every step, and the last step gives q",
          "[coding]") {
  for (const Options o : kAllOptions) {
    const RandomBands r = random_bands(21, o);
    const std::vector<uint8_t> stream = encode_all(r);
    // A second encoder and a decoder in lockstep; the decoder reads only up
    // to the byte position the encoder reports after each step.
    RangeEncoder enc;
    BitplaneCoder<EncoderSide> e(r.layout);
    e.side.coder = &enc;
    fill(e, r);
    RangeDecoder dec;
    dec.append(stream);
    REQUIRE(dec.start());
    BitplaneCoder<DecoderSide> d(r.layout);
    d.side.coder = &dec;
    std::mt19937 rng(4);
    while (!e.finished()) {
      e.code_step();
      d.code_step();
      REQUIRE(dec.position() == enc.decoder_position());
      if (rng() % 97 == 0 || e.finished()) require_same_state(e, d);
    }
    REQUIRE(d.finished());
    for (size_t b = 0; b < r.q.size(); ++b) {
      const BandCodingState& s = d.bands()[b];
      for (int row = 0; row < s.size; ++row)
        for (int c = 0; c < s.size; ++c) {
          const size_t i = static_cast<size_t>(row) * s.size + c;
          INFO("lazy " << o.lazy << " zero-block " << o.zero_block << " packed " << o.packed << " one estimator "
                       << o.one_estimator << " band " << b << " (" << row << ", " << c << ")");
          REQUIRE(s.value[s.coef_index(row, c)] == r.q[b][i]);
          const uint16_t f = s.flags[s.flag_index(row, c)];
          REQUIRE(((f & kSig) != 0) == (r.q[b][i] != 0));
          if (r.q[b][i]) REQUIRE(((f & kNeg) != 0) == (r.neg[b][i] != 0));
        }
    }
  }
}

TEST_CASE("bit-plane coder: every coder option takes the same decisions, only the bytes differ", "[coding]") {
  // The schedule and every decision are the same whatever the options (lazy
  // refinement codes a later refinement bit raw, zero-block cleanup codes a
  // block's or quadrant's zeros as one symbol, packed refinement reorders a
  // block's refinement bits: how, not what), so after any step count every
  // decoder holds the adaptive one's state.
  const RandomBands a = random_bands(8, Options{});
  const std::vector<uint8_t> sa = encode_all(a);
  for (const Options o : kAllOptions) {
    if (!o.lazy && !o.zero_block && !o.one_estimator) continue;  // (the reference itself)
    const RandomBands z = random_bands(8, o);
    const std::vector<uint8_t> sz = encode_all(z);
    CHECK(sa != sz);
    std::mt19937 rng(9);
    for (int trial = 0; trial < 8; ++trial) {
      const uint64_t steps = trial == 0 ? a.layout.total_steps() : rng() % (a.layout.total_steps() + 1);
      RangeDecoder da, dz;
      da.append(sa);
      dz.append(sz);
      REQUIRE(da.start());
      REQUIRE(dz.start());
      BitplaneCoder<DecoderSide> ca(a.layout), cz(z.layout);
      ca.side.coder = &da;
      cz.side.coder = &dz;
      for (uint64_t k = 0; k < steps; ++k) {
        ca.code_step();
        cz.code_step();
      }
      INFO("lazy " << o.lazy << " zero-block " << o.zero_block << " packed " << o.packed << ", after " << steps
                   << " steps");
      require_same_state(ca, cz);
      REQUIRE_FALSE(da.overrun());
      REQUIRE_FALSE(dz.overrun());
    }
  }
}

TEST_CASE("bit-plane coder: the encoder's fixed models give the configurable model's bytes", "[coding]") {
  // The band encoder codes with AdaptiveBit or SingleBit (the layout's
  // one_estimator), the decoder with ConfigurableBit: the same arithmetic.
  for (const Options o : kAllOptions) {
    const RandomBands r = random_bands(31, o);
    INFO("lazy " << o.lazy << " zero-block " << o.zero_block << " packed " << o.packed << " one estimator "
                 << o.one_estimator);
    if (o.one_estimator) CHECK(encode_all<SingleBit>(r) == encode_all(r));
    else CHECK(encode_all<AdaptiveBit>(r) == encode_all(r));
  }
}

TEST_CASE("bit-plane coder: the parent and plane masks against a per-coefficient loop", "[coding]") {
  std::mt19937_64 rng(99);
  for (int trial = 0; trial < 200; ++trial) {
    // upsample_quadrant: bit 8 r + c of the result is bit 8 (4 qr + r / 2) + 4 qc + c / 2 of m.
    const uint64_t m = rng() & rng();
    for (int qr = 0; qr < 2; ++qr)
      for (int qc = 0; qc < 2; ++qc) {
        uint64_t want = 0;
        for (int r = 0; r < 8; ++r)
          for (int c = 0; c < 8; ++c)
            want |= ((m >> (8 * (4 * qr + r / 2) + 4 * qc + c / 2)) & 1ull) << (8 * r + c);
        REQUIRE(upsample_quadrant(m, qr, qc) == want);
      }
    // above_plane: bit k is top[k] > p, tops 0..30 as bit widths of q < 2^30.
    uint8_t top[64];
    for (uint8_t& t : top) t = static_cast<uint8_t>(rng() % 31);
    for (int p = 0; p < 31; ++p) {
      uint64_t want = 0;
      for (int k = 0; k < 64; ++k) want |= static_cast<uint64_t>(top[k] > p) << k;
      REQUIRE(above_plane(top, p) == want);
    }
  }
}

namespace {

bool significant(const BandCodingState& s, int r, int c) {
  if (r < 0 || c < 0 || r >= s.size || c >= s.size) return false;
  return (s.sig[static_cast<size_t>(r / kBlockSide) * s.blocks + c / kBlockSide] >> ((r % 8) * 8 + c % 8)) & 1;
}

uint64_t fnv1a(const std::vector<uint8_t>& bytes) {
  uint64_t h = 1469598103934665603ull;
  for (uint8_t b : bytes) h = (h ^ b) * 1099511628211ull;
  return h;
}

}  // namespace

TEST_CASE("bit-plane coder: the flags' neighbour and parent bits against the significance masks", "[coding]") {
  // The contexts come from the flags (kNb*, kParentSig), which the coder sets
  // when a coefficient becomes significant; a wrong mark would change encoder
  // and decoder alike, so the lockstep tests would not see it. Checked here
  // against the 8-neighbourhood and the parent (r / 2, c / 2) read from the
  // block masks, at random step counts of every option set.
  for (const Options o : kAllOptions) {
    const RandomBands r = random_bands(5, o);
    RangeEncoder enc;
    BitplaneCoder<EncoderSide> e(r.layout);
    e.side.coder = &enc;
    fill(e, r);
    std::mt19937 rng(3);
    int checks = 0;
    while (!e.finished()) {
      e.code_step();
      if (rng() % 211 != 0 && !e.finished()) continue;
      ++checks;
      for (const BandCodingState& s : e.bands()) {
        const BandCodingState* parent = s.parent >= 0 ? &e.bands()[s.parent] : nullptr;
        for (int row = 0; row < s.size; ++row)
          for (int c = 0; c < s.size; ++c) {
            const uint16_t f = s.flags[s.flag_index(row, c)];
            uint16_t want = 0;
            if (significant(s, row, c - 1)) want |= kNbW;
            if (significant(s, row, c + 1)) want |= kNbE;
            if (significant(s, row - 1, c)) want |= kNbN;
            if (significant(s, row + 1, c)) want |= kNbS;
            if (significant(s, row - 1, c - 1)) want |= kNbNW;
            if (significant(s, row - 1, c + 1)) want |= kNbNE;
            if (significant(s, row + 1, c - 1)) want |= kNbSW;
            if (significant(s, row + 1, c + 1)) want |= kNbSE;
            if (parent && significant(*parent, row / 2, c / 2)) want |= kParentSig;
            if (significant(s, row, c)) want |= kSig;
            REQUIRE((f & ~kNeg) == want);
          }
      }
    }
    REQUIRE(checks > 5);
  }
  // The context of each flag word (indexed by the whole word, kSig and kNeg
  // ignored): with n = f >> 2, parent * 27 + h * 9 + v * 3 + min(d, 2).
  for (int f = 0; f < kFlagWords; ++f) {
    const int n = f >> 2;
    const int h = std::popcount(static_cast<unsigned>(n & 3)), v = std::popcount(static_cast<unsigned>(n & 12));
    const int d = std::min(std::popcount(static_cast<unsigned>(n & 0xF0)), 2);
    REQUIRE(kNeighbourContexts.ctx[f] == (n >> 8) * 27 + h * 9 + v * 3 + d);
  }
  // Every flag bit is below kFlagWords.
  REQUIRE((kSig | kNeg | kNbW | kNbE | kNbN | kNbS | kNbNW | kNbNE | kNbSW | kNbSE | kParentSig) == kFlagWords - 1);
}

TEST_CASE("bit-plane coder: the encoder's kept block contexts against the active blocks", "[coding]") {
  // The encoder keeps each block's context (BandCodingState::block_ctx) as
  // blocks become active instead of reading its neighbours and parent per
  // symbol; the decoder reads them. A wrong kept context changes the
  // encoder's bytes only, which the lockstep tests catch as a mismatch, but
  // not where. Checked after every step (a block's context changes within
  // the cleanup pass where its neighbours become active, and is read there)
  // against the definition: 2 if one of the 4 neighbour blocks is active,
  // + 1 if the parent block (min(bx / 2, n - 1), min(by / 2, n - 1)) of the
  // parent band (n blocks per side) is.
  for (const Options o : kAllOptions)
    for (const int M : {48, 96}) {
      const RandomBands r = random_bands(9, o, M, 2);
      RangeEncoder enc;
      BitplaneCoder<EncoderSide> e(r.layout);
      e.side.coder = &enc;
      fill(e, r);
      const auto active = [](const BandCodingState& t, int y, int x) {
        return y >= 0 && x >= 0 && y < t.blocks && x < t.blocks && t.active[static_cast<size_t>(y) * t.blocks + x];
      };
      long checked = 0, wrong = 0, with_parent = 0, with_neighbour = 0;
      while (!e.finished()) {
        e.code_step();
        for (const BandCodingState& s : e.bands()) {
          const int n = s.blocks;
          REQUIRE(s.block_ctx.size() == static_cast<size_t>(n) * n);
          for (int by = 0; by < n; ++by)
            for (int bx = 0; bx < n; ++bx) {
              const int nbr = active(s, by, bx - 1) || active(s, by, bx + 1) || active(s, by - 1, bx) ||
                              active(s, by + 1, bx);
              int parent = 0;
              if (s.parent >= 0) {
                const BandCodingState& ps = e.bands()[s.parent];
                parent = active(ps, std::min(by / 2, ps.blocks - 1), std::min(bx / 2, ps.blocks - 1));
              }
              ++checked;
              with_parent += parent;
              with_neighbour += nbr;
              wrong += s.block_ctx[static_cast<size_t>(by) * n + bx] != nbr * 2 + parent;
            }
        }
      }
      INFO("options " << o.lazy << o.zero_block << o.packed << o.one_estimator << ", M = " << M);
      REQUIRE(wrong == 0);
      REQUIRE(with_parent > 0);
      REQUIRE(with_neighbour > 0);
      REQUIRE(with_neighbour < checked);  // (some blocks were seen before a neighbour became active)
    }
}

TEST_CASE("bit-plane coder: the packed refinement's kernels against the definition, AVX2 bit for bit", "[coding]") {
  // refine_block_scalar against the definition (bit p of q, value |= q &
  // 2^p, known = p over m, the rest untouched; w the bits of `later` in
  // order; the sum of |absu - (value + 2^p)| by lane k % 4 in increasing k,
  // then (0 + 2) + (1 + 3)), and refine_block_avx2 against it bit for bit,
  // sums included (they label the packets' PSNRs: every CPU must give the
  // same double). Lanes outside m hold garbage (NaN |u|, any value), which
  // the AVX2 kernel reads and must neither use nor change.
  std::mt19937_64 rng(17);
  const RefineKernel best = refine_kernel();
  const bool simd = best != refine_kernel(true);
  if (!simd) WARN("no AVX2 + BMI2 on this CPU: only the scalar kernel is checked");
  int compared = 0;
  for (int trial = 0; trial < 20000; ++trial) {
    const int p = static_cast<int>(rng() % 30);
    uint32_t mag[64], value[64];
    uint8_t known[64];
    double absu[64];
    const uint64_t m = rng() & rng() & (trial % 7 == 0 ? ~0ull : rng() | rng());
    const uint64_t later = m & rng();
    for (int k = 0; k < 64; ++k) {
      if ((m >> k) & 1) {
        const int width = p + 2 + static_cast<int>(rng() % static_cast<uint64_t>(30 - p - 1 + 1));  // q >= 2^(p+1)
        const uint32_t q = static_cast<uint32_t>(((1ull << (std::min(width, 30) - 1)) | rng()) & ((1ull << std::min(width, 30)) - 1));
        mag[k] = q | (2u << p);
        value[k] = mag[k] & ~((2u << p) - 1);  // the bits above p
        known[k] = static_cast<uint8_t>(p + 1);
        absu[k] = static_cast<double>(mag[k]) + static_cast<double>(rng() % 1000000) / 1e6;
      } else {
        mag[k] = static_cast<uint32_t>(rng());
        value[k] = static_cast<uint32_t>(rng());
        known[k] = static_cast<uint8_t>(rng());
        absu[k] = k % 5 == 0 ? std::nan("") : static_cast<double>(rng() % 1000);
      }
    }
    // The definition.
    uint32_t want_value[64];
    uint8_t want_known[64];
    double lane[4] = {0, 0, 0, 0};
    uint64_t want_bits = 0, want_w = 0;
    int i = 0;
    for (int k = 0; k < 64; ++k) {
      want_value[k] = value[k];
      want_known[k] = known[k];
      if (!((m >> k) & 1)) continue;
      const uint32_t bit = (mag[k] >> p) & 1u;
      want_bits |= static_cast<uint64_t>(bit) << k;
      if ((later >> k) & 1) want_w |= static_cast<uint64_t>(bit) << i++;
      lane[k % 4] += std::fabs(absu[k] - (static_cast<double>(value[k]) + std::ldexp(1.0, p)));
      want_value[k] = value[k] | (bit << p);
      want_known[k] = static_cast<uint8_t>(p);
    }
    const double want_sum = (lane[0] + lane[2]) + (lane[1] + lane[3]);
    for (const RefineKernel kernel : {refine_kernel(true), best}) {
      uint32_t v[64];
      uint8_t kn[64];
      std::copy(value, value + 64, v);
      std::copy(known, known + 64, kn);
      const RefineResult r = kernel(v, kn, mag, absu, m, later, p);
      INFO("trial " << trial << ", p " << p << (kernel == refine_kernel(true) ? ", scalar" : ", best"));
      REQUIRE(r.bits == want_bits);
      REQUIRE(r.w == want_w);
      REQUIRE(std::memcmp(&r.sum, &want_sum, sizeof(double)) == 0);
      REQUIRE(std::equal(v, v + 64, want_value));
      REQUIRE(std::equal(kn, kn + 64, want_known));
      ++compared;
    }
  }
  CHECK(compared == 40000);
}

TEST_CASE("bit-plane coder: the streams of fixed bands keep their bytes", "[coding]") {
  // FNV-1a of the stream of random_bands(21) for each option set, as coded by
  // 4d58424: a change of the scan, a context or the model shows here even
  // when encoder and decoder change together (the lockstep tests pass then).
  // A deliberate change of the bytes updates these.
  const uint64_t want[] = {0x0c2992fdcd6986e2ull, 0x97c278c5300f0140ull, 0x2bbeef3faa358094ull, 0x877faf5ad6b4af3bull,
                           0xcc08ee876ca54671ull, 0x51d6a30f0438702full, 0x7fe5ccea2fc363a7ull, 0x1208011f1272814bull};
  int i = 0;
  for (const Options o : kAllOptions) {
    const RandomBands r = random_bands(21, o);
    const std::vector<uint8_t> s = o.one_estimator ? encode_all<SingleBit>(r) : encode_all<AdaptiveBit>(r);
    INFO("option set " << i);
    CHECK(fnv1a(s) == want[i]);
    ++i;
  }
}

TEST_CASE("bit-plane coder: the encoder's reusing constructor starts every view as a fresh coder", "[coding]") {
  // BitplaneCoder(layout, states) keeps an earlier coder's arrays
  // (server/band_encoder.cpp reuses one per thread): after it, every
  // per-band field and block array must be a fresh coder's, whatever the
  // earlier coder's layout and wherever it stopped (a prefix leaves visited
  // bits inside a plane, packed refinement its refined bits); with the flags
  // stored as the quantiser does (fill), the same bytes.
  struct Shape {
    int M, J;
  };
  const Shape shapes[] = {{48, 2}, {48, 1}, {32, 2}};
  int compared = 0;
  for (const Options& o : kAllOptions)
    for (const Shape& a : shapes)
      for (const Shape& b : shapes)
        for (const int eighths : {1, 3, 5, 8}) {
          INFO("options " << o.lazy << o.zero_block << o.packed << o.one_estimator << " from " << a.M << "/" << a.J
                          << " stopped at " << eighths << "/8 to " << b.M << "/" << b.J);
          const RandomBands ra = random_bands(21, o, a.M, a.J), rb = random_bands(22, o, b.M, b.J);
          RangeEncoder ea;
          BitplaneCoder<EncoderSide> earlier(ra.layout);
          earlier.side.coder = &ea;
          fill(earlier, ra);
          earlier.run(earlier.total_steps() * eighths / 8, [](uint64_t, uint64_t, double) { return true; });
          BitplaneCoder<EncoderSide> reused(rb.layout, earlier.take_states()), fresh(rb.layout);
          REQUIRE(reused.bands().size() == fresh.bands().size());
          for (size_t k = 0; k < fresh.bands().size(); ++k) {
            const BandCodingState& x = reused.bands()[k];
            const BandCodingState& y = fresh.bands()[k];
            REQUIRE(x.size == y.size);
            REQUIRE(x.stride == y.stride);
            REQUIRE(x.blocks == y.blocks);
            REQUIRE(x.cls == y.cls);
            REQUIRE(x.parent == y.parent);
            REQUIRE(x.child == y.child);
            REQUIRE(x.dirty == y.dirty);
            REQUIRE(x.flag_offset == y.flag_offset);
            REQUIRE(x.active == y.active);
            REQUIRE(x.sig == y.sig);
            REQUIRE(x.visited == y.visited);
            REQUIRE(x.valid == y.valid);
            if (o.packed) REQUIRE(x.refined == y.refined);
            REQUIRE(x.block_ctx == y.block_ctx);
            REQUIRE(x.flags.size() == y.flags.size());
          }
          REQUIRE(reused.total_steps() == fresh.total_steps());
          RangeEncoder er, ef;
          reused.side.coder = &er;
          fresh.side.coder = &ef;
          fill(reused, rb);
          fill(fresh, rb);
          while (!fresh.finished()) fresh.code_step();
          reused.run(reused.total_steps(), [](uint64_t, uint64_t, double) { return true; });
          REQUIRE(reused.finished());
          er.flush();
          ef.flush();
          REQUIRE(er.out() == ef.out());
          ++compared;
        }
  CHECK(compared == 8 * 3 * 3 * 4);
}

TEST_CASE("bit-plane coder: the blocks' places against the division by the blocks per side", "[coding]") {
  // BandCodingState::place replaces block / blocks and block % blocks in the
  // passes: every entry must be what the division gives, for band sides that
  // are no multiple of 8 (25, 50, 100: partial blocks) and blocks per side
  // that are no power of two (3, 4, 7, 13), on both sides and after the
  // reusing constructor changed the shapes (a band of the same size keeps its
  // places; its relatives' entries follow the relatives).
  struct Shape {
    int M, J;
  };
  const Shape shapes[] = {{48, 2}, {200, 3}, {200, 2}, {40, 1}, {200, 3}, {32, 2}, {48, 2}};
  const auto check = [](const std::vector<BandCodingState>& bands) {
    int checked = 0;
    for (const BandCodingState& s : bands) {
      const int n = s.blocks;
      REQUIRE(s.place.size() == static_cast<size_t>(n) * n);
      for (int i = 0; i < n * n; ++i) {
        const int by = i / n, bx = i % n;
        const BandCodingState::BlockPlace& pl = s.place[i];
        INFO("band of size " << s.size << ", block " << i);
        REQUIRE(pl.by == by);
        REQUIRE(pl.bx == bx);
        REQUIRE(static_cast<size_t>(pl.flag) == s.flag_index(by * kBlockSide, bx * kBlockSide));
        if (s.child >= 0) {
          const BandCodingState& cs = bands[s.child];
          REQUIRE(static_cast<size_t>(pl.child_flag) == cs.flag_index(2 * by * kBlockSide, 2 * bx * kBlockSide));
        }
        if (s.parent >= 0) {
          const BandCodingState& ps = bands[s.parent];
          REQUIRE(pl.parent_block == (by / 2) * ps.blocks + bx / 2);  // (the clamp to n - 1 never acts)
        }
        ++checked;
      }
    }
    return checked;
  };
  std::vector<RandomBands> rs;
  for (const Shape& sh : shapes) rs.push_back(random_bands(21, Options{true, true, true, true}, sh.M, sh.J));
  int checked = 0;
  for (const RandomBands& r : rs) {
    BitplaneCoder<DecoderSide> dec(r.layout);
    checked += check(dec.bands());
    BitplaneCoder<EncoderSide> enc(r.layout);
    checked += check(enc.bands());
  }
  std::vector<BandCodingState> states = BitplaneCoder<EncoderSide>(rs[0].layout).take_states();
  for (const RandomBands& r : rs) {
    BitplaneCoder<EncoderSide> reused(r.layout, std::move(states));
    checked += check(reused.bands());
    states = reused.take_states();
  }
  CHECK(checked > 3 * 2000);
}
