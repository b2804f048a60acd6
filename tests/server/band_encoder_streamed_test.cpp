// Streamed coding (server/band_encoder.h PacketSink): the packets handed on
// while the stream is coded are the whole stream's, byte for byte, and a sink
// that says stop ends the encode there.

#include <catch2/catch.hpp>

#include <algorithm>
#include <vector>

#include "common/error.h"
#include "server/band_encoder.h"
#include "tests/support/coded_view_support.h"

using namespace fwvr;

namespace {

bool same(const CodedPacket& a, const CodedPacket& b) {
  return a.offset == b.offset && a.length == b.length && a.steps == b.steps && a.psnr_db == b.psnr_db;
}

bool same_packets(std::span<const CodedPacket> a, std::span<const CodedPacket> b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), same);
}

}  // namespace

TEST_CASE("band encoder: a packet sink gets the whole stream's packets and bytes while it is coded", "[coding][streamed]") {
  struct Case {
    int M, J;
    Wavelet w;
    int finest;
  };
  for (const Case& t : {Case{128, 3, Wavelet::kCdf97, 1}, Case{128, 3, Wavelet::kHaar, 1},
                        Case{128, 3, Wavelet::kCdf97, 2}, Case{256, 3, Wavelet::kCdf97, 1}}) {
    INFO("M " << t.M << " " << wavelet_name(t.w) << " finest " << t.finest);
    const auto view = testing::coded_test_view(t.M, t.w, t.J);
    const FilterBank bank = make_filter_bank(t.w, t.M);
    CodingOptions o;
    o.finest_level = t.finest;
    const EncodedView full = encode_view(view.bands, bank, o);
    REQUIRE(full.complete);
    REQUIRE(full.packets.size() > 4);

    size_t calls = 0, seen = 0;
    bool prefixes = true, grows = true, final_bytes = true, layout_same = true;
    const auto layout = coding::serialise_layout(full.layout);
    const EncodedView streamed = encode_view(
        view.bands, bank, o,
        [&](const coding::CodedLayout& l, std::span<const uint8_t> bytes, std::span<const CodedPacket> packets) {
          ++calls;
          layout_same &= coding::serialise_layout(l) == layout;
          grows &= packets.size() > seen;
          seen = packets.size();
          // The packets so far are the whole stream's first ones, and their
          // bytes (every byte handed on) are final: the whole stream's.
          prefixes &= packets.size() <= full.packets.size() &&
                      same_packets(packets, std::span<const CodedPacket>(full.packets).first(packets.size()));
          final_bytes &= bytes.size() <= full.stream.size() &&
                         std::equal(bytes.begin(), bytes.end(), full.stream.begin()) &&
                         packets.back().offset + packets.back().length <= bytes.size();
          return true;
        });
    CHECK(layout_same);
    CHECK(grows);
    CHECK(prefixes);
    CHECK(final_bytes);
    // One call per step that finished a packet: most packets leave before
    // the end (the last ones wait for the flush and the final marks).
    CHECK(calls > 1);
    CHECK(seen >= full.packets.size() / 2);
    CHECK(seen < full.packets.size());
    // One encode: the same stream, packets and marks as without a sink.
    REQUIRE(streamed.complete);
    CHECK(streamed.stream == full.stream);
    CHECK(same_packets(streamed.packets, full.packets));
    REQUIRE(streamed.marks.size() == full.marks.size());
    for (size_t i = 0; i < full.marks.size(); ++i) {
      CHECK(streamed.marks[i].bytes == full.marks[i].bytes);
      CHECK(streamed.marks[i].steps == full.marks[i].steps);
      CHECK(streamed.marks[i].error == full.marks[i].error);
      CHECK(streamed.psnr_db(streamed.marks[i]) == full.psnr_db(full.marks[i]));
    }
  }
}

TEST_CASE("band encoder: a packet sink that says stop ends the encode with the packets it got", "[coding][streamed]") {
  const int M = 128, J = 3;
  const auto view = testing::coded_test_view(M, Wavelet::kCdf97, J);
  const FilterBank bank = make_filter_bank(Wavelet::kCdf97, M);
  const CodingOptions o;
  const EncodedView full = encode_view(view.bands, bank, o);
  for (int stop_at : {1, 3}) {
    int calls = 0;
    size_t got = 0;
    const EncodedView v = encode_view(view.bands, bank, o,
                                      [&](const coding::CodedLayout&, std::span<const uint8_t>,
                                          std::span<const CodedPacket> packets) {
                                        got = packets.size();
                                        return ++calls < stop_at;
                                      });
    INFO("stop at call " << stop_at);
    CHECK(calls == stop_at);  // not called again after a stop
    CHECK_FALSE(v.complete);
    REQUIRE(v.packets.size() == got);
    CHECK(same_packets(v.packets, std::span<const CodedPacket>(full.packets).first(got)));
    CHECK(v.stream.size() < full.stream.size() / 2);
    CHECK(std::equal(v.stream.begin(), v.stream.end(), full.stream.begin()));
    CHECK(v.packets.back().offset + v.packets.back().length <= v.stream.size());
  }
}

TEST_CASE("band encoder: a packet sink takes no budget, target, prefix or start byte", "[coding][streamed][invalid]") {
  const int M = 64, J = 2;
  const auto view = testing::coded_test_view(M, Wavelet::kHaar, J);
  const FilterBank bank = make_filter_bank(Wavelet::kHaar, M);
  const PacketSink sink = [](const coding::CodedLayout&, std::span<const uint8_t>, std::span<const CodedPacket>) {
    return true;
  };
  for (int k = 0; k < 4; ++k) {
    CodingOptions o;
    if (k == 0) o.byte_budget = 1000;
    if (k == 1) o.target_psnr_db = 40;
    if (k == 2) o.code_bytes = 2000;
    if (k == 3) o.start_byte = 600;
    INFO("case " << k);
    CHECK_THROWS_AS(encode_view(view.bands, bank, o, sink), Error);
  }
}
