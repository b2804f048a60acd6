#include <catch2/catch.hpp>

#include <algorithm>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "common/coding/coded_layout.h"
#include "common/coding/range_coder.h"
#include "common/error.h"

using namespace fwvr;
using namespace fwvr::coding;

TEST_CASE("range coder: decodes what it encoded, and the encoder knows the decoder's byte position",
          "[coding]") {
  std::mt19937 rng(7);
  // Symbols from four sources of very different skew (p(1) = 0.5, 0.1, 0.01,
  // 0.999), each with its own adaptive model.
  const double p1[4] = {0.5, 0.1, 0.01, 0.999};
  std::vector<int> src, bits;
  for (int i = 0; i < 200000; ++i) {
    const int s = static_cast<int>(rng() % 4);
    src.push_back(s);
    bits.push_back(std::uniform_real_distribution<double>(0, 1)(rng) < p1[s] ? 1 : 0);
  }
  RangeEncoder enc;
  AdaptiveBit em[4];
  std::vector<uint64_t> position(bits.size());
  for (size_t i = 0; i < bits.size(); ++i) {
    enc.encode(em[src[i]], bits[i]);
    position[i] = enc.decoder_position();
  }
  enc.flush();
  const std::vector<uint8_t>& out = enc.out();
  // Flushed length: 4 + normalisations = the decoder position after the last symbol.
  REQUIRE(out.size() == position.back());

  RangeDecoder dec;
  dec.append(out);
  REQUIRE(dec.start());
  AdaptiveBit dm[4];
  for (size_t i = 0; i < bits.size(); ++i) {
    REQUIRE(dec.decode(dm[src[i]]) == bits[i]);
    REQUIRE(dec.position() == position[i]);
  }
  REQUIRE_FALSE(dec.overrun());
  // Adaptive coding reaches near the entropy of the mixture: sum of the
  // sources' binary entropies (0.25 (1 + 0.469 + 0.081 + 0.011) bits per
  // symbol = 0.390) plus the cost of adaptation; allow 5 %.
  const double bits_per_symbol = 8.0 * out.size() / bits.size();
  CHECK(bits_per_symbol < 0.390 * 1.05);
}

TEST_CASE("range coder: raw bits among adaptive ones decode exactly and cost one bit each", "[coding]") {
  // Raw bits (encode_raw) halve the range, so n of them cost n bits of range;
  // the byte accounting must stay exact through them. The stream: every third
  // symbol adaptive (p(1) = 0.05), the others raw and uniform; expected size
  // (2/3 + 1/3 h(0.05)) bits per symbol, h(0.05) = 0.286, plus 4 % for the
  // adaptation (the fast estimator's noise costs 10-20 % of the skewed
  // source's entropy, which is an eighth of the total) and the split's rounding.
  std::mt19937 rng(13);
  const int n = 300000;
  std::vector<int> bits(n);
  for (int i = 0; i < n; ++i)
    bits[i] = i % 3 == 0 ? (std::uniform_real_distribution<double>(0, 1)(rng) < 0.05 ? 1 : 0) : static_cast<int>(rng() & 1);
  RangeEncoder enc;
  AdaptiveBit em;
  std::vector<uint64_t> position(n);
  for (int i = 0; i < n; ++i) {
    if (i % 3 == 0) enc.encode(em, bits[i]);
    else enc.encode_raw(bits[i]);
    position[i] = enc.decoder_position();
  }
  enc.flush();
  REQUIRE(enc.out().size() == position.back());
  RangeDecoder dec;
  dec.append(enc.out());
  REQUIRE(dec.start());
  AdaptiveBit dm;
  for (int i = 0; i < n; ++i) {
    const int b = i % 3 == 0 ? dec.decode(dm) : dec.decode_raw();
    REQUIRE(b == bits[i]);
    REQUIRE(dec.position() == position[i]);
  }
  REQUIRE_FALSE(dec.overrun());
  const double bits_per_symbol = 8.0 * enc.out().size() / n;
  CHECK(bits_per_symbol < (2.0 / 3 + 0.286 / 3) * 1.04);
  CHECK(bits_per_symbol > (2.0 / 3) * 0.99);  // raw bits cannot be compressed
}

TEST_CASE("range coder: groups of 1 to 8 raw bits among adaptive ones decode exactly and cost one bit each",
          "[coding]") {
  // encode_raw_bits(v, n) splits the range into 2^n equal parts: n bits of
  // range, with the byte accounting exact through them (packed refinement).
  // The stream: adaptive symbols (p(1) = 0.05) between groups of random
  // sizes 1..8, each uniform; expected size: the groups' bits plus
  // h(0.05) = 0.286 bits per adaptive symbol, plus 4 % (as for single raw
  // bits above) of the whole.
  std::mt19937 rng(29);
  const int n = 100000;
  std::vector<int> bits(n), sizes(n);
  std::vector<uint32_t> values(n);
  double raw_bits = 0;
  for (int i = 0; i < n; ++i) {
    bits[i] = std::uniform_real_distribution<double>(0, 1)(rng) < 0.05 ? 1 : 0;
    sizes[i] = 1 + static_cast<int>(rng() % 8);
    values[i] = static_cast<uint32_t>(rng()) & ((1u << sizes[i]) - 1);
    raw_bits += sizes[i];
  }
  RangeEncoder enc;
  AdaptiveBit em;
  std::vector<uint64_t> position(2 * n);
  for (int i = 0; i < n; ++i) {
    enc.encode(em, bits[i]);
    position[2 * i] = enc.decoder_position();
    enc.encode_raw_bits(values[i], sizes[i]);
    position[2 * i + 1] = enc.decoder_position();
  }
  enc.flush();
  REQUIRE(enc.out().size() == position.back());
  RangeDecoder dec;
  dec.append(enc.out());
  REQUIRE(dec.start());
  AdaptiveBit dm;
  for (int i = 0; i < n; ++i) {
    REQUIRE(dec.decode(dm) == bits[i]);
    REQUIRE(dec.position() == position[2 * i]);
    REQUIRE(dec.decode_raw_bits(sizes[i]) == values[i]);
    REQUIRE(dec.position() == position[2 * i + 1]);
  }
  REQUIRE_FALSE(dec.overrun());
  const double total_bits = 8.0 * enc.out().size();
  CHECK(total_bits < (raw_bits + 0.286 * n) * 1.04);
  CHECK(total_bits > raw_bits * 0.99);  // raw bits cannot be compressed

  // Random bytes (a corrupt stream): every group still decodes to a value below 2^n.
  RangeDecoder junk;
  std::vector<uint8_t> noise(4000);
  for (uint8_t& b : noise) b = static_cast<uint8_t>(rng());
  junk.append(noise);
  REQUIRE(junk.start());
  for (int i = 0; i < 3000; ++i) {
    const int k = 1 + static_cast<int>(rng() % 8);
    REQUIRE(junk.decode_raw_bits(k) < (1u << k));
    junk.decode(dm);
  }
}

namespace {

// The same symbols through encode() and encode_select(), both cursors' bytes
// and models compared; skewed and even sources, so that both outcomes and the
// models' clamps near 0 and 2^16 are reached.
template <class Model>
void require_select_same(Model proto) {
  std::mt19937 rng(11);
  const double p1[3] = {0.5, 0.02, 0.98};
  RangeEncoder a, b;
  Model ma[3] = {proto, proto, proto}, mb[3] = {proto, proto, proto};
  RangeEncoder::Cursor ca = a.cursor(), cb = b.cursor();
  for (int i = 0; i < 100000; ++i) {
    const int s = static_cast<int>(rng() % 3);
    const int bit = std::uniform_real_distribution<double>(0, 1)(rng) < p1[s] ? 1 : 0;
    ca.encode(ma[s], bit);
    cb.encode_select(mb[s], bit);
  }
  a.commit(ca);
  b.commit(cb);
  a.flush();
  b.flush();
  REQUIRE(a.out().size() > 1000);
  REQUIRE(a.out() == b.out());
  for (int s = 0; s < 3; ++s) REQUIRE(ma[s].p0() == mb[s].p0());
}

}  // namespace

TEST_CASE("range coder: encode_select (no branch on the bit) codes the bytes and model updates of encode",
          "[coding]") {
  require_select_same(AdaptiveBit{});
  require_select_same(SingleBit{});
  ConfigurableBit single;
  single.configure(true);
  require_select_same(single);
  require_select_same(ConfigurableBit{});
}

TEST_CASE("range coder: a decoder that runs past its bytes reports an overrun and reads nothing", "[coding]") {
  RangeEncoder enc;
  AdaptiveBit m;
  for (int i = 0; i < 1000; ++i) enc.encode(m, i % 3 == 0);
  enc.flush();
  std::vector<uint8_t> half(enc.out().begin(), enc.out().begin() + enc.out().size() / 2);
  RangeDecoder dec;
  dec.append(half);
  REQUIRE(dec.start());
  AdaptiveBit dm;
  for (int i = 0; i < 1000; ++i) dec.decode(dm);
  CHECK(dec.overrun());

  RangeDecoder short_dec;
  short_dec.append(std::vector<uint8_t>{1, 2, 3});
  CHECK_FALSE(short_dec.start());
}

namespace {

CodedLayout sample_layout() {
  CodedLayout l;
  l.wavelet = Wavelet::kCdf97;
  l.size = 64;
  l.levels = 2;
  l.finest_level = 2;
  l.planes = 12;
  l.delta = 0.01f;
  l.image_range = 40.f;
  l.bands = coded_band_order(64, 2, 2);
  for (size_t b = 0; b < l.bands.size(); ++b) l.bands[b].step = 0.01f * static_cast<float>(b + 1);
  return l;
}

}  // namespace

TEST_CASE("coded layout: byte form round trip, and every malformed header refused", "[coding]") {
  const CodedLayout l = sample_layout();
  // Band order: A_2, then D1..D3 of level 2; 8 x 8 blocks of 16 x 16 bands.
  REQUIRE(l.bands.size() == 4);
  CHECK(l.bands[0].kind == BandKind::kApproximation);
  CHECK(l.bands[0].size == 16);
  CHECK(l.bands[3].level == 2);
  CHECK(l.bands[3].kind == BandKind::kDetail3);
  CHECK(l.total_blocks() == 4 * 4);
  CHECK(l.total_steps() == 12u * 3 * 16);

  const std::vector<uint8_t> bytes = serialise_layout(l);
  size_t used = 0;
  const CodedLayout back = parse_layout(bytes, &used);
  CHECK(used == bytes.size());
  CHECK(back.size == 64);
  CHECK(back.levels == 2);
  CHECK(back.finest_level == 2);
  CHECK(back.planes == 12);
  CHECK(back.delta == l.delta);
  CHECK_FALSE(back.lazy_refinement);
  for (size_t b = 0; b < l.bands.size(); ++b) CHECK(back.bands[b].step == l.bands[b].step);
  CHECK(back.spatial_levels == 0);
  CHECK(bytes.size() == 20 + 4 * l.bands.size());
  CHECK(std::string(bytes.begin(), bytes.begin() + 4) == "FWC2");
  // The options byte carries lazy refinement.
  CodedLayout lazy = l;
  lazy.lazy_refinement = true;
  const std::vector<uint8_t> lazy_bytes = serialise_layout(lazy);
  REQUIRE(lazy_bytes.size() == bytes.size());
  CHECK(lazy_bytes[10] == 1);
  CHECK(bytes[10] == 0);
  CHECK(parse_layout(lazy_bytes).lazy_refinement);
  CHECK_FALSE(parse_layout(lazy_bytes).zero_block);
  CHECK_FALSE(back.zero_block);
  // ... and zero-block cleanup (bit 1), with lazy refinement or without.
  for (bool with_lazy : {false, true}) {
    CodedLayout z = l;
    z.lazy_refinement = with_lazy;
    z.zero_block = true;
    const std::vector<uint8_t> z_bytes = serialise_layout(z);
    REQUIRE(z_bytes.size() == bytes.size());
    CHECK(z_bytes[10] == (with_lazy ? 3 : 2));
    const CodedLayout z_back = parse_layout(z_bytes);
    CHECK(z_back.zero_block);
    CHECK(z_back.lazy_refinement == with_lazy);
  }
  // The first coded servers' "FWC1": no options byte and no K (adaptive, K = 0).
  std::vector<uint8_t> v1 = bytes;
  v1[3] = '1';
  v1.erase(v1.begin() + 10, v1.begin() + 12);
  size_t used1 = 0;
  const CodedLayout old = parse_layout(v1, &used1);
  CHECK(used1 == v1.size());
  CHECK_FALSE(old.lazy_refinement);
  CHECK_FALSE(old.zero_block);
  CHECK(old.spatial_levels == 0);
  CHECK(old.planes == 12);
  for (size_t b = 0; b < l.bands.size(); ++b) CHECK(old.bands[b].step == l.bands[b].step);

  // Spatial levels: K = 2 spatial bands of A_2 (16 x 16 -> a 4 x 4 top band) ahead of the Fourier details.
  CodedLayout spatial = l;
  spatial.spatial_levels = 2;
  spatial.bands = coded_band_order(64, 2, 2, 2);
  REQUIRE(spatial.bands.size() == 1 + 3 * 2 + 3);
  CHECK(spatial.bands[0].level == 4);
  CHECK(spatial.bands[0].size == 4);
  CHECK(spatial.bands[1].level == 4);
  CHECK(spatial.bands[4].level == 3);
  CHECK(spatial.bands[4].size == 8);
  CHECK(spatial.bands[7].level == 2);
  CHECK(spatial.bands[7].size == 16);
  for (size_t b = 0; b < spatial.bands.size(); ++b) spatial.bands[b].step = 0.5f + static_cast<float>(b);
  const std::vector<uint8_t> spatial_bytes = serialise_layout(spatial);
  CHECK(spatial_bytes[11] == 2);
  const CodedLayout spatial_back = parse_layout(spatial_bytes);
  CHECK(spatial_back.spatial_levels == 2);
  REQUIRE(spatial_back.bands.size() == spatial.bands.size());
  for (size_t b = 0; b < spatial.bands.size(); ++b) CHECK(spatial_back.bands[b].step == spatial.bands[b].step);
  // More spatial levels than A_J's side allows (16 / 2^4 = 1 < 2): refused.
  CodedLayout deep = spatial;
  deep.spatial_levels = 3;
  deep.bands = coded_band_order(64, 2, 2, 3);
  for (CodedBandInfo& b : deep.bands) b.step = 1.f;
  CHECK_NOTHROW(validate_layout(deep));  // 16 / 2^3 = 2
  deep.wavelet = Wavelet::kHaar;  // (so that only K can be what is refused)
  CHECK_NOTHROW(validate_layout(deep));
  deep.size = 32;
  deep.bands = coded_band_order(32, 2, 2, 3);
  for (CodedBandInfo& b : deep.bands) b.step = 1.f;
  CHECK_THROWS_AS(validate_layout(deep), Error);  // 8 / 2^3 = 1

  // Every truncation.
  for (size_t n = 0; n < bytes.size(); ++n)
    CHECK_THROWS_AS(parse_layout(std::span<const uint8_t>(bytes.data(), n)), Error);
  auto with = [&](size_t at, uint8_t v) {
    std::vector<uint8_t> b = bytes;
    b[at] = v;
    return b;
  };
  CHECK_THROWS_AS(parse_layout(with(0, 'X')), Error);  // magic
  CHECK_THROWS_AS(parse_layout(with(3, '3')), Error);  // "FWC3": no such coder
  CHECK_THROWS_AS(parse_layout(with(10, 4)), Error);   // packed refinement without lazy refinement
  CHECK_NOTHROW(parse_layout(with(10, 5)));            // ... and with it
  CHECK(parse_layout(with(10, 7)).packed_refinement);
  CHECK(parse_layout(with(10, 8)).one_estimator);     // one estimator (bit 3)
  CHECK_FALSE(parse_layout(with(10, 7)).one_estimator);
  CHECK(serialise_layout(parse_layout(with(10, 15)))[10] == 15);
  CHECK_THROWS_AS(parse_layout(with(10, 16)), Error);  // an unknown option bit
  CHECK_THROWS_AS(parse_layout(with(10, 0x80)), Error);  // another
  CHECK_THROWS_AS(parse_layout(with(11, 9)), Error);   // K = 9 spatial levels
  CHECK_THROWS_AS(parse_layout(with(4, 9)), Error);    // wavelet
  CHECK_THROWS_AS(parse_layout(with(5, 65)), Error);   // M = 65: odd
  CHECK_THROWS_AS(parse_layout(with(6, 0x40)), Error); // M = 0x4040: too large
  CHECK_THROWS_AS(parse_layout(with(7, 0)), Error);    // J = 0
  CHECK_THROWS_AS(parse_layout(with(7, 5)), Error);    // J = 5: too deep for cdf97 at 64 (steps for 4 bands follow, too few)
  CHECK_THROWS_AS(parse_layout(with(8, 0)), Error);    // finest level 0
  CHECK_THROWS_AS(parse_layout(with(8, 4)), Error);    // finest level > J + 1
  CHECK_THROWS_AS(parse_layout(with(9, 31)), Error);   // planes
  // A step that is NaN, 0, negative, infinite.
  for (float bad : {std::numeric_limits<float>::quiet_NaN(), 0.f, -1.f, std::numeric_limits<float>::infinity()}) {
    std::vector<uint8_t> b = bytes;
    std::memcpy(&b[20 + 4 * 3], &bad, 4);
    CHECK_THROWS_AS(parse_layout(b), Error);
  }
}
