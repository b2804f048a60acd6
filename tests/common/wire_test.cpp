// Framing, prefix limits, payload packing and the dataset name rule
// (common/wire.h), without sockets.

#include <catch2/catch.hpp>

#include <limits>

#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/util/delimited_message_util.h>

#include "common/wire.h"

using namespace fwvr;

namespace {

v1::ClientMessage sample_view_request(uint64_t id) {
  v1::ClientMessage m;
  auto* r = m.mutable_view_request();
  r->set_request_id(id);
  r->mutable_direction()->set_x(1);
  r->mutable_direction()->set_y(-0.5);
  r->set_size(256);
  r->set_levels(3);
  r->set_wavelet("spline2");
  r->set_kernel("cubic");
  r->set_interacting(true);
  return m;
}

v1::ErrorCode code_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const ProtocolError& e) {
    return e.code();
  }
  return v1::ERROR_UNSPECIFIED;
}

}  // namespace

TEST_CASE("frames round-trip through the decoder, byte by byte and in one piece", "[wire]") {
  std::string stream;
  for (uint64_t id = 1; id <= 5; ++id) stream += encode_frame(sample_view_request(id), kMaxClientFrameBytes);
  v1::ClientMessage empty;  // a zero-length frame is legal
  stream += encode_frame(empty, kMaxClientFrameBytes);
  for (size_t chunk : {size_t{1}, size_t{7}, stream.size()}) {
    FrameDecoder decoder(kMaxClientFrameBytes);
    std::vector<v1::ClientMessage> got;
    for (size_t pos = 0; pos < stream.size(); pos += chunk) {
      decoder.feed(stream.data() + pos, std::min(chunk, stream.size() - pos));
      v1::ClientMessage m;
      size_t bytes = 0;
      while (decoder.next(m, &bytes)) {
        CHECK(bytes == frame_size(m.ByteSizeLong()));
        got.push_back(m);
      }
    }
    REQUIRE(got.size() == 6);
    for (uint64_t id = 1; id <= 5; ++id) {
      REQUIRE(got[id - 1].has_view_request());
      CHECK(got[id - 1].view_request().request_id() == id);
      CHECK(got[id - 1].view_request().wavelet() == "spline2");
      CHECK(got[id - 1].view_request().direction().y() == -0.5);
    }
    CHECK(got[5].body_case() == v1::ClientMessage::BODY_NOT_SET);
    CHECK_FALSE(decoder.mid_frame());
  }
}

TEST_CASE("encode_frame is protobuf's delimited format", "[wire]") {
  const std::string frame = encode_frame(sample_view_request(42), kMaxClientFrameBytes);
  google::protobuf::io::ArrayInputStream in(frame.data(), static_cast<int>(frame.size()));
  v1::ClientMessage m;
  bool clean_eof = false;
  REQUIRE(google::protobuf::util::ParseDelimitedFromZeroCopyStream(&m, &in, &clean_eof));
  CHECK(m.view_request().request_id() == 42);
  CHECK(frame_size(m.ByteSizeLong()) == frame.size());
}

TEST_CASE("encode_frame refuses a frame over the limit", "[wire]") {
  v1::ServerMessage m;
  m.mutable_band()->set_payload(std::string(1000, 'x'));
  CHECK(code_of([&] { encode_frame(m, 1000); }) == v1::ERROR_FRAME_TOO_LARGE);
  CHECK_NOTHROW(encode_frame(m, 2000));
}

TEST_CASE("an oversized length prefix is refused before its body arrives", "[wire]") {
  // 0xff 0xff 0xff 0xff 0x0f = 2^32 - 1: the decoder must throw on the byte
  // that pushes the value over the limit, long before the prefix ends and
  // without reserving anything.
  const uint8_t huge[] = {0xff, 0xff, 0xff, 0xff, 0x0f};
  FramePrefixDecoder prefix(kMaxClientFrameBytes);
  CHECK_FALSE(prefix.feed(huge[0]));
  CHECK_FALSE(prefix.feed(huge[1]));  // 16383 so far: still below 64 KiB
  CHECK(code_of([&] { prefix.feed(huge[2]); }) == v1::ERROR_FRAME_TOO_LARGE);

  FrameDecoder decoder(kMaxClientFrameBytes);
  CHECK(code_of([&] { decoder.feed(huge, sizeof huge); }) == v1::ERROR_FRAME_TOO_LARGE);

  // Exactly at the limit is fine; one more is not.
  FramePrefixDecoder at_limit(300);
  CHECK_FALSE(at_limit.feed(0x80 | (300 & 0x7f)));
  CHECK(at_limit.feed(300 >> 7));
  CHECK(at_limit.length() == 300);
  FramePrefixDecoder over(299);
  over.feed(0x80 | (300 & 0x7f));
  CHECK(code_of([&] { over.feed(300 >> 7); }) == v1::ERROR_FRAME_TOO_LARGE);
}

TEST_CASE("a varint prefix longer than five bytes is garbage", "[wire]") {
  const uint8_t bad[] = {0x80, 0x80, 0x80, 0x80, 0x80, 0x00};
  FrameDecoder decoder(size_t{1} << 40);
  CHECK(code_of([&] { decoder.feed(bad, sizeof bad); }) == v1::ERROR_BAD_FRAME);
}

TEST_CASE("a truncated frame stays pending and is reported as mid-frame", "[wire]") {
  const std::string frame = encode_frame(sample_view_request(7), kMaxClientFrameBytes);
  FrameDecoder decoder(kMaxClientFrameBytes);
  decoder.feed(frame.data(), frame.size() - 3);
  v1::ClientMessage m;
  CHECK_FALSE(decoder.next(m));
  CHECK(decoder.mid_frame());
  decoder.feed(frame.data() + frame.size() - 3, 3);
  CHECK(decoder.next(m));
  CHECK(m.view_request().request_id() == 7);
  CHECK_FALSE(decoder.mid_frame());
}

TEST_CASE("garbage bodies are refused with BAD_FRAME", "[wire]") {
  // Field 1, wire type 7 (does not exist) and a length-delimited field whose
  // length runs past the end of the body.
  for (const std::string& body : {std::string("\x0f\x01\x02", 3), std::string("\x0a\x7f\x01", 3),
                                  std::string("\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff", 11)}) {
    std::string frame(1, static_cast<char>(body.size()));
    frame += body;
    FrameDecoder decoder(kMaxClientFrameBytes);
    decoder.feed(frame.data(), frame.size());
    v1::ClientMessage m;
    CHECK(code_of([&] { decoder.next(m); }) == v1::ERROR_BAD_FRAME);
  }
}

TEST_CASE("the parser clears before it parses (ParseDelimited merges)", "[wire]") {
  v1::ServerMessage a;
  a.mutable_dataset_list()->add_datasets()->set_name("one");
  const std::string frame = encode_frame(a, 1 << 20);
  v1::ServerMessage m;
  parse_frame_body(frame.data() + 1, frame.size() - 1, m);
  parse_frame_body(frame.data() + 1, frame.size() - 1, m);
  CHECK(m.dataset_list().datasets_size() == 1);
}

TEST_CASE("dataset names are names, never paths", "[wire]") {
  for (const std::string& ok : {std::string("phantom"), std::string("CThead"), std::string("ct-head_2.v1"),
                               std::string("a"), std::string("A.b"), std::string(64, 'x')}) {
    CHECK(valid_dataset_name(ok));
  }
  for (const std::string& bad : {std::string(), std::string(65, 'x'), std::string("."), std::string(".."),
                                std::string("../etc/passwd"), std::string("/etc/passwd"),
                                std::string("a/b"), std::string("a..b"), std::string("a b"),
                                std::string("a\\b"), std::string("na\0me", 5), std::string("caf\xc3\xa9"),
                                std::string("x:y")}) {
    CHECK_FALSE(valid_dataset_name(bad));
    CHECK(code_of([&] { check_dataset_name(bad); }) == v1::ERROR_BAD_NAME);
  }
}

TEST_CASE("band payloads are int16 little-endian and checked on the way in", "[wire]") {
  QuantisedBand band;
  band.level = 2;
  band.kind = BandKind::kDetail3;
  band.size = 4;
  band.scale = 0.25f;
  band.values.resize(2 * 4 * 3);
  for (size_t i = 0; i < band.values.size(); ++i) band.values[i] = static_cast<int16_t>(i * 1001 - 12000);
  band.values[0] = -32767;
  band.values[1] = 32767;
  v1::Band message;
  band_to_message(band, 9, 3, message);
  CHECK(message.payload().size() == band_payload_bytes(4));
  CHECK(static_cast<uint8_t>(message.payload()[0]) == 0x01);  // -32767 = 0x8001, low byte first
  CHECK(static_cast<uint8_t>(message.payload()[1]) == 0x80);
  const QuantisedBand back = band_from_message(message, 1024);
  CHECK(back.values == band.values);
  CHECK(back.level == 2);
  CHECK(back.kind == BandKind::kDetail3);
  CHECK(back.scale == 0.25f);

  v1::Band short_payload = message;
  short_payload.mutable_payload()->pop_back();
  CHECK(code_of([&] { band_from_message(short_payload, 1024); }) == v1::ERROR_BAD_FRAME);
  v1::Band odd_size = message;
  odd_size.set_size(5);
  CHECK(code_of([&] { band_from_message(odd_size, 1024); }) == v1::ERROR_BAD_FRAME);
  CHECK(code_of([&] { band_from_message(message, 2); }) == v1::ERROR_BAD_FRAME);
  // The wire is where a band's kind, level and scale are checked (the layers
  // behind it assert): the kinds outside 0..3, a level above 30, a negative
  // or non-finite scale.
  for (int kind : {-1, 4, 7}) {
    v1::Band bad_kind = message;
    bad_kind.set_kind(static_cast<v1::BandKind>(kind));
    CHECK(code_of([&] { band_from_message(bad_kind, 1024); }) == v1::ERROR_BAD_FRAME);
  }
  v1::Band bad_level = message;
  bad_level.set_level(31);
  CHECK(code_of([&] { band_from_message(bad_level, 1024); }) == v1::ERROR_BAD_FRAME);
  for (float scale : {-1.f, std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    v1::Band bad_scale = message;
    bad_scale.set_scale(scale);
    CHECK(code_of([&] { band_from_message(bad_scale, 1024); }) == v1::ERROR_BAD_FRAME);
  }
}

namespace {

QuantisedBand sample_band(int size, BandKind kind, int level) {
  QuantisedBand band;
  band.level = level;
  band.kind = kind;
  band.size = size;
  band.scale = 0.5f;
  band.values.resize(band_payload_bytes(size) / 2);
  for (size_t i = 0; i < band.values.size(); ++i) band.values[i] = static_cast<int16_t>(i * 7919 % 65535 - 32767);
  return band;
}

// A view header of M = 32, J = 1: A_1, D1_1, D2_1, D3_1, all 16^2 (576-byte payloads).
v1::ViewHeader sample_header() {
  v1::ViewHeader h;
  h.set_request_id(5);
  h.set_size(32);
  h.set_levels(1);
  for (int k = 0; k < 4; ++k) {
    auto* b = h.add_bands();
    b->set_level(1);
    b->set_kind(static_cast<v1::BandKind>(k));
    b->set_size(16);
  }
  return h;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const ProtocolError& e) {
    CHECK(e.code() == v1::ERROR_BAD_FRAME);
    CHECK(e.fatal());
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("bands split into chunks whose payloads concatenate to the band", "[wire][chunks]") {
  const QuantisedBand band = sample_band(16, BandKind::kDetail2, 1);
  const std::string whole = pack_int16_le(band.values);
  REQUIRE(whole.size() == 576);
  CHECK(chunk_count(576, 0) == 1);
  CHECK(chunk_count(576, 576) == 1);
  CHECK(chunk_count(576, 575) == 2);
  CHECK(chunk_count(576, 100) == 6);
  for (size_t chunk : {size_t{0}, size_t{100}, size_t{288}, size_t{576}, size_t{4096}}) {
    const auto chunks = band_to_chunks(band, 5, 2, chunk);
    REQUIRE(chunks.size() == chunk_count(576, chunk));
    std::string joined;
    for (const auto& c : chunks) {
      CHECK(c.chunk_offset() == joined.size());
      CHECK(c.band_bytes() == 576);
      CHECK(c.index() == 2);
      CHECK(c.scale() == 0.5f);
      CHECK(c.payload().size() <= (chunk ? chunk : 576));
      joined += c.payload();
    }
    CHECK(joined == whole);
    // The assembler gives the band back only with its last chunk.
    BandAssembler a;
    a.reset(sample_header());
    for (size_t i = 0; i < chunks.size(); ++i) {
      auto got = a.add(chunks[i]);
      REQUIRE(got.has_value() == (i + 1 == chunks.size()));
      CHECK(a.partial() == (i + 1 < chunks.size()));
      if (got) {
        CHECK(got->values == band.values);
        CHECK(got->kind == BandKind::kDetail2);
        CHECK(got->scale == 0.5f);
      }
    }
  }
  // A version-1 message (no chunk fields) is a whole band.
  v1::Band v1_band;
  band_to_message(band, 5, 2, v1_band);
  CHECK(v1_band.band_bytes() == 0);
  BandAssembler a;
  a.reset(sample_header());
  auto got = a.add(v1_band);
  REQUIRE(got);
  CHECK(got->values == band.values);
}

TEST_CASE("malformed chunk sequences are refused with a clear error", "[wire][chunks][invalid]") {
  const auto chunks = band_to_chunks(sample_band(16, BandKind::kApproximation, 1), 5, 0, 200);  // 200, 200, 176
  REQUIRE(chunks.size() == 3);
  const auto fresh = [] {
    BandAssembler a;
    a.reset(sample_header());
    return a;
  };
  {  // out of order: the second chunk is missing
    BandAssembler a = fresh();
    a.add(chunks[0]);
    CHECK_THAT(error_of([&] { a.add(chunks[2]); }), Catch::Contains("offset 400, expected 200"));
  }
  {  // overlapping: a chunk repeated
    BandAssembler a = fresh();
    a.add(chunks[0]);
    CHECK_THAT(error_of([&] { a.add(chunks[0]); }), Catch::Contains("overlapping"));
  }
  {  // a first chunk that does not start at 0
    BandAssembler a = fresh();
    CHECK_THAT(error_of([&] { a.add(chunks[1]); }), Catch::Contains("expected 0"));
  }
  {  // oversized: band_bytes not the band's size, a huge band_bytes, a chunk past the end
    BandAssembler a = fresh();
    v1::Band c = chunks[0];
    c.set_band_bytes(577);
    CHECK_THAT(error_of([&] { a.add(c); }), Catch::Contains("expected 576"));
    c.set_band_bytes(uint64_t{1} << 62);
    CHECK_THAT(error_of([&] { a.add(c); }), Catch::Contains("expected 576"));
    a.add(chunks[0]);
    a.add(chunks[1]);
    v1::Band past = chunks[2];
    past.mutable_payload()->append(10, 'x');
    CHECK_THAT(error_of([&] { a.add(past); }), Catch::Contains("runs past"));
    // A single message that claims to be the whole band but is too long.
    v1::Band whole;
    band_to_message(sample_band(16, BandKind::kApproximation, 1), 5, 0, whole);
    whole.mutable_payload()->push_back('x');
    BandAssembler b = fresh();
    CHECK_THAT(error_of([&] { b.add(whole); }), Catch::Contains("expected 576"));
  }
  {  // missing: the next band begins while this one is incomplete
    BandAssembler a = fresh();
    a.add(chunks[0]);
    const auto next = band_to_chunks(sample_band(16, BandKind::kDetail1, 1), 5, 1, 200);
    CHECK_THAT(error_of([&] { a.add(next[0]); }), Catch::Contains("band 0 is incomplete (200 of 576 bytes)"));
  }
  {  // empty chunk, changed scale, slot mismatch, unknown index, band repeated
    BandAssembler a = fresh();
    v1::Band empty = chunks[0];
    empty.clear_payload();
    CHECK_THAT(error_of([&] { a.add(empty); }), Catch::Contains("empty chunk"));
    a.add(chunks[0]);
    v1::Band rescaled = chunks[1];
    rescaled.set_scale(0.25f);
    CHECK_THAT(error_of([&] { a.add(rescaled); }), Catch::Contains("scale"));
    BandAssembler b = fresh();
    v1::Band wrong = chunks[0];
    wrong.set_size(8);
    CHECK_THAT(error_of([&] { b.add(wrong); }), Catch::Contains("does not match the view header"));
    wrong = chunks[0];
    wrong.set_index(4);
    CHECK_THAT(error_of([&] { b.add(wrong); }), Catch::Contains("index outside"));
    for (const auto& c : chunks) b.add(c);
    CHECK_THAT(error_of([&] { b.add(chunks[0]); }), Catch::Contains("repeated"));
  }
  {  // clear() drops a partial band (a superseded view); a new header starts afresh
    BandAssembler a = fresh();
    a.add(chunks[0]);
    a.clear();
    CHECK_FALSE(a.partial());
    a.reset(sample_header());
    a.add(chunks[0]);
    a.add(chunks[1]);
    CHECK(a.add(chunks[2]).has_value());
  }
}
