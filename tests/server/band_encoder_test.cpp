#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <string>
#include <thread>
#include <vector>

#include "client/band_decoder.h"
#include "client/fourier_wavelet_reconstruction.h"
#include "client/progressive_image.h"
#include "common/coding/coded_layout.h"
#include "common/error.h"
#include "render/image_metrics.h"
#include "common/image_synthesis.h"
#include "server/band_encoder.h"
#include "tests/support/coded_view_support.h"

using namespace fwvr;

TEST_CASE("band gains: the energy of a unit coefficient's picture, against the reconstruction itself", "[coding]") {
  // One coefficient = 1 at (3, 5) of each band, through the nonpyramidal FWR
  // and the inverse FFT: sum of squares of the picture = gain (Parseval; the
  // tolerance is float rounding of the tables and the FFT).
  const int M = 128;
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const int J = std::min(3, max_levels(w, M));
    const FilterBank bank = make_filter_bank(w, M);
    const auto order = coding::coded_band_order(M, J, 1);
    const std::vector<double> gains = coding::band_gains(bank, J, order);
    NonpyramidalReconstructor rec(bank, J);
    ImageSynthesiser synth(M);
    for (size_t b = 0; b < order.size(); ++b) {
      const int L = order[b].size;
      AlignedVector<float> c(static_cast<size_t>(L) * L, 0.f);
      c[3 * L + 5 % L] = 1.f;
      HalfSpectrum x(L);
      FftPlan::r2c_3d(1, L, L, FftEffort::kEstimate).execute_r2c(c.data(), x.data());
      HalfSpectrum acc(M);
      rec.add(acc, order[b].level, order[b].kind, x);
      const Image img = synth.synthesise(acc);
      double e = 0;
      for (float v : img.pixels) e += static_cast<double>(v) * v;
      INFO(wavelet_name(w) << " band " << b);
      CHECK(e == Approx(gains[b]).epsilon(1e-4));
      if (w == Wavelet::kHaar) CHECK(gains[b] == Approx(1.0).epsilon(1e-6));  // orthonormal
    }
  }
}

TEST_CASE("band encoder: PsnrScale is 10 log10(range^2 / (mse_per_unit error)), 999 dB without error", "[coding]") {
  const PsnrScale s{2.0, 1e-4};
  CHECK(s(0.0) == 999.0);
  CHECK(s(-1.0) == 999.0);  // a sum that rounding took below 0
  CHECK(s(1.0) == Approx(10.0 * std::log10(4.0 / 1e-4)).epsilon(1e-12));
  CHECK(s(4e4) == Approx(0.0).margin(1e-12));   // mse = range^2
  CHECK(s(1e-300) == 999.0);                    // capped
  CHECK(PsnrScale{0.0, 1e-4}(1.0) == -999.0);  // no range
}

TEST_CASE("band encoder: each packet carries the steps and the PSNR of the last mark at or below its end", "[coding]") {
  // The marks keep error sums and psnr_db(mark) converts one: a packet's
  // float PSNR must be that conversion of its mark, bit for bit, streamed
  // or not, cut by a budget or not.
  const int M = 128, J = 3;
  const auto view = testing::coded_test_view(M, Wavelet::kCdf97, J);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  CodingOptions budget;
  budget.byte_budget = 3000;
  budget.start_byte = 600;
  for (const CodingOptions& o : {CodingOptions{}, budget}) {
    const EncodedView e = encode_view(view.bands, bank, o);
    REQUIRE(e.packets.size() > 2);
    REQUIRE(e.marks.size() > e.packets.size());
    CHECK(e.psnr_scale.range == Approx(e.layout.image_range).epsilon(1e-6));
    for (const CodedPacket& p : e.packets) {
      const auto it = std::upper_bound(e.marks.begin(), e.marks.end(), p.offset + p.length,
                                       [](uint64_t v, const RateMark& m) { return v < m.bytes; });
      REQUIRE(it != e.marks.begin());
      const RateMark& m = *std::prev(it);
      CHECK(m.steps == p.steps);
      CHECK(p.psnr_db == static_cast<float>(e.psnr_db(m)));
    }
  }
}

TEST_CASE("band encoder: the stream is deterministic, and budget, target and start byte only cut it", "[coding]") {
  const int M = 128, J = 3;
  const auto view = testing::coded_test_view(M, Wavelet::kCdf97, J);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  CodingOptions o;
  const EncodedView full = encode_view(view.bands, bank, o);
  const EncodedView again = encode_view(view.bands, bank, o);
  REQUIRE(full.complete);
  CHECK(full.stream == again.stream);
  CHECK(coding::serialise_layout(full.layout) == coding::serialise_layout(again.layout));

  // Packets: contiguous from 0, at most max_payload, steps and PSNR non-decreasing, ending the stream.
  uint64_t pos = 0, steps = 0;
  float last_psnr = -1e9f;
  for (const CodedPacket& p : full.packets) {
    CHECK(p.offset == pos);
    CHECK(p.length <= o.max_payload);
    CHECK(p.length > 0);
    CHECK(p.steps >= steps);
    CHECK(p.psnr_db >= last_psnr);
    pos += p.length;
    steps = p.steps;
    last_psnr = p.psnr_db;
  }
  CHECK(pos == full.stream.size());
  CHECK(steps == full.layout.total_steps());

  CodingOptions budget = o;
  budget.byte_budget = 1000;
  const EncodedView cut = encode_view(view.bands, bank, budget);
  CHECK_FALSE(cut.complete);
  uint64_t sent = 0;
  for (const CodedPacket& p : cut.packets) sent += p.length;
  CHECK(sent <= 1000);
  CHECK(sent > 900);  // packets end on steps, a few bytes short of the budget at most
  REQUIRE(cut.stream.size() >= sent);
  CHECK(std::equal(cut.stream.begin(), cut.stream.end(), full.stream.begin()));
  // The same packets as the full stream's, up to the cut.
  CHECK(cut.packets.back().steps <= full.packets[1].steps);

  CodingOptions resume = o;
  resume.start_byte = sent;
  const EncodedView rest = encode_view(view.bands, bank, resume);
  REQUIRE_FALSE(rest.packets.empty());
  CHECK(rest.packets.front().offset == sent);
  CHECK(rest.packets.back().offset + rest.packets.back().length == full.stream.size());

  CodingOptions target = o;
  target.target_psnr_db = 45;
  const EncodedView t = encode_view(view.bands, bank, target);
  REQUIRE_FALSE(t.packets.empty());
  CHECK(t.packets.back().psnr_db >= 45);
  if (t.packets.size() > 1) CHECK(t.packets[t.packets.size() - 2].psnr_db < 45);
  CHECK(std::equal(t.stream.begin(), t.stream.end(), full.stream.begin()));
}

TEST_CASE("band encoder: a prefix (code_bytes) has the whole stream's first packets and bytes", "[coding]") {
  const int M = 128, J = 3;
  const auto view = testing::coded_test_view(M, Wavelet::kCdf97, J);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  CodingOptions o;
  const EncodedView full = encode_view(view.bands, bank, o);
  REQUIRE(full.complete);
  REQUIRE(full.stream.size() > 4000);
  // Hand-picked prefixes, then a sweep at a step prime to the packet size:
  // coding must go on until a mark at or below the final bytes reaches
  // `want` (a step that ends past it is not final at first), or the last
  // packet may fall short of want - max_payload, for some wants only.
  std::vector<uint64_t> wants = {600, 700, 2400, 4000};
  for (uint64_t w = 601; w < 4000; w += 53) wants.push_back(w);
  for (uint64_t want : wants) {
    CodingOptions p = o;
    p.code_bytes = want;
    const EncodedView pre = encode_view(view.bands, bank, p);
    INFO("code_bytes " << want);
    CHECK_FALSE(pre.complete);
    REQUIRE(!pre.packets.empty());
    REQUIRE(pre.packets.size() <= full.packets.size());
    for (size_t k = 0; k < pre.packets.size(); ++k) {
      CHECK(pre.packets[k].offset == full.packets[k].offset);
      CHECK(pre.packets[k].length == full.packets[k].length);
      CHECK(pre.packets[k].steps == full.packets[k].steps);
      CHECK(pre.packets[k].psnr_db == full.packets[k].psnr_db);
    }
    const CodedPacket& last = pre.packets.back();
    // Covered: the first want bytes less at most one packet (the one the
    // prefix's end would have cut is left out).
    CHECK(last.offset + last.length + o.max_payload >= want);
    // Exactly: every packet of the whole stream whose longest possible
    // extent (offset + max_payload) lies within the first want bytes.
    const auto within = std::count_if(full.packets.begin(), full.packets.end(), [&](const CodedPacket& q) {
      return q.offset + o.max_payload <= want;
    });
    CHECK(pre.packets.size() >= static_cast<size_t>(within));
    REQUIRE(pre.stream.size() >= last.offset + last.length);
    CHECK(std::equal(pre.stream.begin(), pre.stream.begin() + (last.offset + last.length), full.stream.begin()));
  }
  CodingOptions all = o;
  all.code_bytes = full.stream.size() + 1;  // beyond the end: the whole stream
  const EncodedView whole = encode_view(view.bands, bank, all);
  CHECK(whole.complete);
  CHECK(whole.stream == full.stream);
  CHECK(whole.packets.size() == full.packets.size());
  CodingOptions both = o;
  both.code_bytes = 1000;
  both.byte_budget = 1000;
  CHECK_THROWS_AS(encode_view(view.bands, bank, both), Error);
}

TEST_CASE("band encoder: its PSNR estimate follows the measured one", "[coding]") {
  // The estimate sums (u - u')^2 per coefficient, exact for haar (orthonormal
  // synthesis); for cdf97 and spline2 the bases are not orthogonal and the
  // range is estimated from the approximation. Measured here (128^2 phantom):
  // within 1.5 dB for every wavelet; allowed: 3 dB.
  const int M = 128;
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const int J = std::min(3, max_levels(w, M));
    const auto view = testing::coded_test_view(M, w, J);
    const FilterBank bank = make_filter_bank(w, M);
    const EncodedView e = encode_view(view.bands, bank, CodingOptions{});
    // The reference: the unquantised bands through the same reconstruction.
    const Image ref = testing::exact_image(view, bank, J);
    BandDecoder d(e.layout);
    ProgressiveImage img(bank, J);
    for (size_t i = 0; i < e.packets.size(); i += 3) {
      const CodedPacket& p = e.packets[i];
      d.feed(0, std::span<const uint8_t>(e.stream).first(p.offset + p.length), p.steps);
      d.refine(img);
      const double measured = psnr(img.image(), ref);
      INFO(wavelet_name(w) << " packet " << i << " estimate " << p.psnr_db << " measured " << measured);
      CHECK(std::fabs(p.psnr_db - measured) < 3.0);
    }
  }
}

TEST_CASE("band encoder: refuses bands that do not fit and options out of range", "[coding]") {
  const auto view = testing::coded_test_view(64, Wavelet::kHaar, 2);
  const FilterBank bank = make_filter_bank(Wavelet::kHaar, 64);
  CodingOptions o;
  o.finest_level = 4;
  CHECK_THROWS_AS(encode_view(view.bands, bank, o), Error);
  o = {};
  o.final_psnr_db = 0;
  CHECK_THROWS_AS(encode_view(view.bands, bank, o), Error);
  o = {};
  o.max_payload = 8;
  CHECK_THROWS_AS(encode_view(view.bands, bank, o), Error);
  CHECK_THROWS_AS(encode_view(view.bands, make_filter_bank(Wavelet::kHaar, 128), CodingOptions{}), Error);
  WaveletBands nan = view.bands;
  nan.details[0][1](3, 4) = cfloat(std::nanf(""), 0.f);
  CHECK_THROWS_AS(encode_view(nan, bank, CodingOptions{}), Error);
}

TEST_CASE("band encoder: a finest level above 1 codes only the coarser bands, and the estimate counts the rest",
          "[coding]") {
  // The viewport rule sends details down to finest_level only (and an
  // interacting request the approximation alone, finest_level = J + 1). The
  // uncoded bands' error enters the PSNR estimate by Parseval from their half
  // arrays; compared here with the measured PSNR against the full-band picture
  // (same 3 dB as above; measured within 0.1 dB at finest level 2 and J + 1).
  const int M = 128, J = 3;
  const auto view = testing::coded_test_view(M, Wavelet::kCdf97, J);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  const Image ref = testing::exact_image(view, bank, J);
  for (int finest : {2, J + 1}) {
    CodingOptions o;
    o.finest_level = finest;
    const EncodedView e = encode_view(view.bands, bank, o);
    REQUIRE(e.layout.bands.size() ==
            static_cast<size_t>(1 + 3 * e.layout.spatial_levels + 3 * (J + 1 - finest)));
    BandDecoder d(e.layout);
    d.feed(0, e.stream, e.layout.total_steps());
    ProgressiveImage img(bank, J);
    d.refine(img);
    const double measured = psnr(img.image(), ref);
    INFO("finest level " << finest << ": estimate " << e.packets.back().psnr_db << " measured " << measured);
    CHECK(std::fabs(e.packets.back().psnr_db - measured) < 3.0);
    // The whole stream of a finest level above 1 stops short of the full picture.
    CHECK(measured < 70);
  }
}

TEST_CASE("band encoder: spatial levels of A_J start from a smaller top band and end at the same picture",
          "[coding]") {
  // K = 2 codes A_3 (16 x 16 at M = 128) as a 4 x 4 top band and two levels
  // of spatial details (common/coding/spatial_dwt.h); the client undoes them
  // before its r2c. The whole streams of K = 0 and K = 2 give the same
  // picture to the final step's precision, and at a low rate K = 2 is better:
  // measured here 22.2 / 22.7 dB (K = 0 / 2) at 150 bytes, 26.8 / 27.2 at
  // 300, 32.5 / 32.7 at 600; the whole streams 81.83 / 81.84 dB.
  const int M = 128, J = 3;
  const auto view = testing::coded_test_view(M, Wavelet::kCdf97, J);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  const Image ref = testing::exact_image(view, bank, J);
  CodingOptions o;
  o.spatial_levels = 0;
  const EncodedView flat = encode_view(view.bands, bank, o);
  o.spatial_levels = 2;
  const EncodedView deep = encode_view(view.bands, bank, o);
  REQUIRE(flat.layout.spatial_levels == 0);
  REQUIRE(deep.layout.spatial_levels == 2);
  REQUIRE(deep.layout.bands.size() == flat.layout.bands.size() + 6);
  CHECK(deep.layout.bands[0].size == 4);
  CHECK(coding::parse_layout(coding::serialise_layout(deep.layout)).spatial_levels == 2);

  auto picture = [&](const EncodedView& e, uint64_t bytes) {
    uint64_t steps = 0;
    for (const RateMark& m : e.marks)
      if (m.bytes <= bytes) steps = m.steps;
    BandDecoder d(e.layout);
    d.feed(0, std::span<const uint8_t>(e.stream).first(std::min<uint64_t>(bytes, e.stream.size())), steps);
    ProgressiveImage img(bank, J);
    d.refine(img);
    return img.image();
  };
  const Image flat_full = picture(flat, flat.stream.size()), deep_full = picture(deep, deep.stream.size());
  INFO("whole streams: K = 0 " << flat.stream.size() << " bytes, " << psnr(flat_full, ref) << " dB; K = 2 "
                               << deep.stream.size() << " bytes, " << psnr(deep_full, ref) << " dB");
  CHECK(psnr(deep_full, ref) > 74.0);
  CHECK(psnr(deep_full, flat_full) > 74.0);
  for (uint64_t bytes : {150, 300, 600}) {
    const double f = psnr(picture(flat, bytes), ref), d = psnr(picture(deep, bytes), ref);
    INFO(bytes << " bytes: K = 0 " << f << " dB, K = 2 " << d << " dB");
    CHECK(d > f);
  }
}

namespace {

struct ReuseCase {
  int M, J;
  Wavelet wavelet;
  CodingOptions o;
};

// Every output of encode_view but the time, as one comparable record.
struct EncodeRecord {
  std::vector<uint8_t> layout;
  std::vector<uint8_t> stream;
  bool complete = false;
  std::vector<std::array<double, 4>> packets, marks;
  bool operator==(const EncodeRecord&) const = default;
};

EncodeRecord encode_record(const ReuseCase& c) {
  const auto view = testing::coded_test_view(c.M, c.wavelet, c.J);
  const EncodedView e = encode_view(view.bands, make_filter_bank(c.wavelet, c.M), c.o);
  EncodeRecord r;
  r.layout = coding::serialise_layout(e.layout);
  r.stream = e.stream;
  r.complete = e.complete;
  for (const CodedPacket& p : e.packets)
    r.packets.push_back({static_cast<double>(p.offset), static_cast<double>(p.length), static_cast<double>(p.steps),
                         static_cast<double>(p.psnr_db)});
  for (const RateMark& m : e.marks)
    r.marks.push_back({static_cast<double>(m.bytes), static_cast<double>(m.steps), m.error, e.psnr_db(m)});
  return r;
}

}  // namespace

TEST_CASE("band encoder: a thread's views in a row (reused coder state) code as each alone", "[coding]") {
  // The encoder keeps its coder state per thread (server/band_encoder.cpp,
  // spare_states): whatever a view leaves in it must not reach the next.
  // The cases leave each kind of state behind: significant coefficients
  // and their flags everywhere, refined bits (packed refinement), visited
  // bits and inactive blocks of a prefix that stops inside a plane, and
  // band sizes that change (other M, J, spatial levels) or stay.
  std::vector<ReuseCase> cases;
  CodingOptions prefix;
  prefix.code_bytes = 700;
  CodingOptions budget;
  budget.byte_budget = 900;
  CodingOptions plain;
  plain.zero_block = false;
  plain.packed_refinement = false;
  CodingOptions two;
  two.one_estimator = false;
  two.spatial_levels = 0;
  CodingOptions coarse;
  coarse.finest_level = 2;
  cases.push_back({128, 3, Wavelet::kCdf97, CodingOptions{}});  // 0
  cases.push_back({128, 3, Wavelet::kHaar, prefix});             // 1: stops inside a plane
  cases.push_back({64, 2, Wavelet::kHaar, CodingOptions{}});     // 2: other sizes
  cases.push_back({128, 3, Wavelet::kCdf97, plain});             // 3: the same sizes, other passes
  cases.push_back({128, 2, Wavelet::kHaar, two});                // 4: other J, no spatial levels
  cases.push_back({128, 2, Wavelet::kSpline2, budget});          // 5
  cases.push_back({128, 3, Wavelet::kHaar, coarse});             // 6: fewer bands
  // Each alone: on a thread of its own (a fresh state).
  std::vector<EncodeRecord> alone(cases.size());
  for (size_t i = 0; i < cases.size(); ++i) std::thread([&, i] { alone[i] = encode_record(cases[i]); }).join();
  for (size_t i = 0; i < cases.size(); ++i) REQUIRE_FALSE(alone[i].stream.empty());
  // In a row on one thread: A, B, A, and every case after every other.
  const std::vector<int> order = {0, 1, 0, 2, 0, 3, 1, 3, 0, 4, 0, 5, 3, 6, 1, 5, 2, 4, 6, 0, 1, 2, 3, 4, 5, 6};
  std::vector<EncodeRecord> got(order.size());
  std::thread([&] {
    for (size_t j = 0; j < order.size(); ++j) got[j] = encode_record(cases[order[j]]);
  }).join();
  for (size_t j = 0; j < order.size(); ++j) {
    INFO("view " << j << " of the row: case " << order[j]);
    CHECK(got[j] == alone[order[j]]);
  }
}
