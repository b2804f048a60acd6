#include <catch2/catch.hpp>

#include <algorithm>
#include <random>
#include <string>
#include <vector>

#include "client/band_decoder.h"
#include "client/dequantiser.h"
#include "client/progressive_image.h"
#include "common/coding/coded_layout.h"
#include "common/error.h"
#include "render/image_metrics.h"
#include "server/band_encoder.h"
#include "server/quantiser.h"
#include "tests/support/coded_view_support.h"

using namespace fwvr;

namespace {

// Steps decodable with the first `bytes` bytes (the encoder's marks).
uint64_t steps_within(const EncodedView& e, uint64_t bytes) {
  uint64_t s = 0;
  for (const RateMark& m : e.marks)
    if (m.bytes <= bytes) s = m.steps;
  return s;
}

// The stream forms a decoder must read: the default (zero-block cleanup,
// packed refinement, one estimator), the FWC2 form the servers sent before
// them (lazy refinement only), and other combinations of the options byte.
std::vector<CodingOptions> stream_forms() {
  std::vector<CodingOptions> forms;
  for (int f = 0; f < 6; ++f) {
    CodingOptions o;
    o.lazy_refinement = f != 3;
    o.zero_block = f == 0 || f == 3 || f == 4 || f == 5;
    o.packed_refinement = f == 0 || f == 2;
    o.one_estimator = f == 0 || f == 3;
    // (Haar and spline2 views only; the FWC2 form of before has none)
    o.haar_prediction = o.spline2_prediction = f != 1 && f != 5;
    forms.push_back(o);
  }
  return forms;
}

std::string form_name(const CodingOptions& o) {
  return std::string(o.lazy_refinement ? "lazy" : "adaptive") + (o.zero_block ? " zero-block" : "") +
         (o.packed_refinement && o.lazy_refinement ? " packed" : "") + (o.one_estimator ? " one-estimator" : "") +
         (o.haar_prediction ? " detail-prediction" : "");
}

}  // namespace

TEST_CASE("band decoder: every packet boundary decodes, and the error never grows from one to the next",
          "[coding]") {
  const int M = 128;
  for (const CodingOptions& form : stream_forms())
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const int J = std::min(3, max_levels(w, M));
    const auto view = testing::coded_test_view(M, w, J);
    const FilterBank bank = make_filter_bank(w, M);
    const EncodedView e = encode_view(view.bands, bank, form);
    const coding::CodedLayout header = coding::parse_layout(coding::serialise_layout(e.layout));
    REQUIRE(header.zero_block == form.zero_block);
    REQUIRE(header.packed_refinement == (form.packed_refinement && form.lazy_refinement));
    REQUIRE(header.one_estimator == form.one_estimator);
    REQUIRE(header.detail_prediction == (form.haar_prediction && w != Wavelet::kCdf97));
    const Image ref = testing::exact_image(view, bank, J);
    BandDecoder d(header);
    ProgressiveImage img(bank, J);
    double last = 1e300;
    for (const CodedPacket& p : e.packets) {
      d.feed(p.offset, e.payload(p), p.steps);
      CHECK(d.steps_decoded() == p.steps);
      d.refine(img);
      const double err = compare_images(img.image(), ref).rms;
      INFO(form_name(form) << " " << wavelet_name(w) << " packet at " << p.offset << ": rms " << err << " after "
                           << last);
      // Non-increasing up to float rounding of the accumulated changes (1e-6 relative).
      CHECK(err <= last * (1 + 1e-6) + 1e-9);
      last = err;
    }
    CHECK(d.finished());
  }
}

TEST_CASE("band decoder: the whole stream reproduces the raw int16 mode's picture", "[coding]") {
  // Raw mode: every band quantised to int16 (server/quantiser.h), about 96 dB
  // below each band's peak. The coded stream's default final step aims at
  // 80 dB (CodingOptions::final_psnr_db) with the range estimated from the
  // approximation: measured here 78.6 (spline2, J = 2) to 84 dB against the
  // exact picture, 75.9 dB (spline2) between coded and raw; required: 74 dB.
  const int M = 128;
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const int J = std::min(3, max_levels(w, M));
    const auto view = testing::coded_test_view(M, w, J);
    const FilterBank bank = make_filter_bank(w, M);
    ProgressiveImage raw(bank, J);
    raw.add(quantise_band(view.bands.approximation, J, BandKind::kApproximation));
    for (int j = 1; j <= J; ++j)
      for (int k = 0; k < 3; ++k) raw.add(quantise_band(view.bands.details[j - 1][k], j, static_cast<BandKind>(k + 1)));
    const Image raw_image = raw.image();

    const EncodedView e = encode_view(view.bands, bank, CodingOptions{});
    BandDecoder d(e.layout);
    d.feed(0, e.stream, e.layout.total_steps());
    ProgressiveImage img(bank, J);
    d.refine(img);
    INFO(wavelet_name(w));
    CHECK(psnr(img.image(), raw_image) > 74.0);
    CHECK(img.stage() == J);
  }
}

TEST_CASE("band decoder: random byte cuts and random chunking decode to the same state", "[coding]") {
  const int M = 128, J = 3;
  const auto view = testing::coded_test_view(M, Wavelet::kCdf97, J);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  const EncodedView e = encode_view(view.bands, bank, CodingOptions{});
  std::mt19937 rng(11);
  for (int trial = 0; trial < 20; ++trial) {
    const uint64_t cut = rng() % (e.stream.size() + 1);
    const uint64_t steps = steps_within(e, cut);
    // One decoder fed in random chunks (each with the steps its bytes allow), one all at once.
    BandDecoder chunked(e.layout), once(e.layout);
    uint64_t pos = 0;
    while (pos < cut) {
      const uint64_t n = std::min<uint64_t>(cut - pos, 1 + rng() % 700);
      chunked.feed(pos, std::span<const uint8_t>(e.stream).subspan(pos, n), steps_within(e, pos + n));
      pos += n;
    }
    once.feed(0, std::span<const uint8_t>(e.stream).first(cut), steps);
    CHECK(chunked.steps_decoded() == steps);
    CHECK(once.steps_decoded() == steps);
    for (int b = 0; b < static_cast<int>(e.layout.bands.size()); ++b)
      CHECK(chunked.coefficients(b) == once.coefficients(b));
  }
}

TEST_CASE("band decoder: a budget-cut response then a resumed one give the whole stream's picture", "[coding]") {
  const int M = 128, J = 3;
  const auto view = testing::coded_test_view(M, Wavelet::kCdf97, J);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  const EncodedView full = encode_view(view.bands, bank, CodingOptions{});
  CodingOptions o;
  o.byte_budget = 1500;
  const EncodedView first = encode_view(view.bands, bank, o);
  BandDecoder d(first.layout);
  ProgressiveImage img(bank, J);
  for (const CodedPacket& p : first.packets) d.feed(p.offset, first.payload(p), p.steps);
  d.refine(img);
  o.byte_budget = 0;
  o.start_byte = d.bytes_held();
  const EncodedView rest = encode_view(view.bands, bank, o);
  for (const CodedPacket& p : rest.packets) d.feed(p.offset, rest.payload(p), p.steps);
  d.refine(img);
  CHECK(d.finished());

  BandDecoder whole(full.layout);
  whole.feed(0, full.stream, full.layout.total_steps());
  ProgressiveImage ref(bank, J);
  whole.refine(ref);
  // Same coefficients; the pictures differ only by the float rounding of two
  // refinements against one (relative 1e-6 of the range).
  for (int b = 0; b < static_cast<int>(full.layout.bands.size()); ++b) CHECK(d.coefficients(b) == whole.coefficients(b));
  CHECK(compare_images(img.image(), ref.image()).max_abs < 1e-5 * full.layout.image_range);
}

TEST_CASE("band decoder: hostile input ends with fwvr::Error, never a crash", "[coding]") {
  const int M = 64, J = 2;
  const auto view = testing::coded_test_view(M, Wavelet::kCdf97, J);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  const EncodedView e = encode_view(view.bands, bank, CodingOptions{});
  const auto stream = std::span<const uint8_t>(e.stream);

  SECTION("a packet that claims more steps than its bytes hold") {
    BandDecoder d(e.layout);
    CHECK_THROWS_AS(d.feed(0, stream.first(e.packets[0].length), e.layout.total_steps()), Error);
    CHECK_THROWS_AS(d.feed(0, stream, 1), Error);  // failed for good
  }
  SECTION("a gap, too many steps, steps before 4 bytes") {
    BandDecoder d(e.layout);
    CHECK_THROWS_AS(d.feed(10, stream.subspan(10, 20), 0), Error);
    BandDecoder d2(e.layout);
    CHECK_THROWS_AS(d2.feed(0, stream, e.layout.total_steps() + 1), Error);
    BandDecoder d3(e.layout);
    CHECK_THROWS_AS(d3.feed(0, stream.first(3), 1), Error);
  }
  SECTION("a layout that does not validate") {
    coding::CodedLayout bad = e.layout;
    bad.bands[2].step = -1.f;
    CHECK_THROWS_AS(BandDecoder(bad), Error);
    bad = e.layout;
    bad.size = 4096;
    CHECK_THROWS_AS(BandDecoder(bad), Error);
  }
  SECTION("corrupted bytes decode to some picture or throw, and a refinement stays finite") {
    std::mt19937 rng(3);
    for (int trial = 0; trial < 50; ++trial) {
      std::vector<uint8_t> bytes = e.stream;
      for (int k = 0; k < 1 + trial % 5; ++k) bytes[rng() % bytes.size()] ^= static_cast<uint8_t>(1 + rng() % 255);
      BandDecoder d(e.layout);
      try {
        d.feed(0, bytes, e.layout.total_steps());
      } catch (const Error&) {
        continue;
      }
      ProgressiveImage img(bank, J);
      d.refine(img);
      for (float v : img.image().pixels) REQUIRE(std::isfinite(v));
    }
  }
  SECTION("random raw buffers through decode_coded_buffer") {
    // A valid header with random stream bytes and step counts, and random headers.
    std::mt19937 rng(5);
    const std::vector<uint8_t> header = coding::serialise_layout(e.layout);
    int errors = 0;
    for (int trial = 0; trial < 300; ++trial) {
      std::vector<uint8_t> buf = trial % 3 == 0 ? std::vector<uint8_t>() : header;
      if (trial % 3 == 1) buf[rng() % buf.size()] = static_cast<uint8_t>(rng());
      const uint64_t steps = rng() % (e.layout.total_steps() + 2);
      for (int i = 0; i < 8; ++i) buf.push_back(static_cast<uint8_t>(steps >> (8 * i)));
      const size_t n = rng() % 3000;
      for (size_t i = 0; i < n; ++i) buf.push_back(static_cast<uint8_t>(rng()));
      try {
        decode_coded_buffer(buf);
      } catch (const Error&) {
        ++errors;
      }
    }
    CHECK(errors > 0);
  }
}

namespace {

// Two streams of one view (same schedule) decoded to the whole stream and to
// five random step counts (rng seed `seed`) hold the same coefficients: the
// forms differ in how they code their decisions, not in which.
void require_same_decisions(const EncodedView& reference, const coding::CodedLayout& layout,
                            std::span<const uint8_t> stream, unsigned seed) {
  std::mt19937 rng(seed);
  for (int trial = 0; trial < 6; ++trial) {
    const uint64_t steps = trial == 0 ? layout.total_steps() : rng() % (layout.total_steps() + 1);
    BandDecoder a(reference.layout), z(layout);
    a.feed(0, reference.stream, steps);
    z.feed(0, stream, steps);
    for (int b = 0; b < static_cast<int>(layout.bands.size()); ++b) REQUIRE(a.coefficients(b) == z.coefficients(b));
  }
}

}  // namespace

TEST_CASE("band decoder: a lazy stream and an adaptive one of the same view decode to the same coefficients",
          "[coding]") {
  // The lazy stream (the default) codes later refinement bits raw;
  // the adaptive one (what the first coded servers sent) codes them
  // with contexts. Both decode with the same decoder, take the same
  // decisions after any step count, and the raw bits cost little: measured
  // here (128^2 phantom) lazy / adaptive = 1.001 (haar), 0.998 (spline2),
  // 0.998 (cdf97) of the whole stream; allowed: 3 % more.
  const int M = 128;
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const int J = std::min(3, max_levels(w, M));
    const auto view = testing::coded_test_view(M, w, J);
    const FilterBank bank = make_filter_bank(w, M);
    CodingOptions o;
    o.lazy_refinement = false;
    const EncodedView adaptive = encode_view(view.bands, bank, o);
    o.lazy_refinement = true;
    const EncodedView lazy = encode_view(view.bands, bank, o);
    REQUIRE(coding::parse_layout(coding::serialise_layout(lazy.layout)).lazy_refinement);
    REQUIRE_FALSE(coding::parse_layout(coding::serialise_layout(adaptive.layout)).lazy_refinement);
    REQUIRE(lazy.layout.total_steps() == adaptive.layout.total_steps());
    INFO(wavelet_name(w) << ": lazy " << lazy.stream.size() << " bytes, adaptive " << adaptive.stream.size());
    CHECK(lazy.stream.size() < 1.03 * adaptive.stream.size());
    require_same_decisions(adaptive, lazy.layout, lazy.stream, 17);
  }
}

TEST_CASE("band decoder: every stream form of a view decodes to the same coefficients, in about the same bytes",
          "[coding]") {
  // Zero-block cleanup and packed refinement change how the symbols are
  // coded, not which decisions they carry (tests/common/bitplane_coder_test.cpp),
  // so after any step count every form decodes to the same coefficients as
  // the FWC2 form of before (lazy refinement only). Bytes, measured here
  // (128^2 phantom): the default form is 1.002-1.005 of that form's
  // (haar, spline2, cdf97); allowed: 3 % more.
  const int M = 128;
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const int J = std::min(3, max_levels(w, M));
    const auto view = testing::coded_test_view(M, w, J);
    const FilterBank bank = make_filter_bank(w, M);
    const std::vector<CodingOptions> forms = stream_forms();
    const EncodedView old = encode_view(view.bands, bank, forms[1]);
    REQUIRE_FALSE(old.layout.zero_block);
    REQUIRE_FALSE(old.layout.packed_refinement);
    REQUIRE_FALSE(old.layout.one_estimator);
    for (const CodingOptions& form : forms) {
      // Haar prediction codes other coefficients (the predicted details).
      if (w != Wavelet::kCdf97 && form.haar_prediction) continue;
      const EncodedView e = encode_view(view.bands, bank, form);
      REQUIRE(e.layout.total_steps() == old.layout.total_steps());
      INFO(form_name(form) << " " << wavelet_name(w) << ": " << e.stream.size() << " bytes, FWC2 lazy "
                           << old.stream.size());
      if (form.lazy_refinement) CHECK(e.stream.size() < 1.03 * old.stream.size());
      require_same_decisions(old, coding::parse_layout(coding::serialise_layout(e.layout)), e.stream, 23);
    }
  }
}
