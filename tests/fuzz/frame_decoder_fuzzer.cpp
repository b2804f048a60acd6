// libFuzzer harness: the wire's frame decoder (common/wire.h), both ways.
//
// Input: byte 0 picks the direction and how the stream is cut into feed()
// calls, the rest is the stream.
//   bit 0 = 0: client -> server frames (limit kMaxClientFrameBytes, parsed as
//              ClientMessage, as the session reads them);
//   bit 0 = 1: server -> client frames (limit kFuzzServerFrameBytes, parsed as
//              ServerMessage and fed to the client's BandAssembler: a
//              ViewHeader resets it, a Band is assembled).
//   bits 1-7:  feed() chunk size 1 + (byte >> 1) (1..128 bytes), so prefixes
//              and bodies arrive split at every place.
// Checked besides ASan/UBSan: only ProtocolError comes out; a frame longer
// than the limit is never accepted (the decoder must refuse its prefix
// before the body exists); every parsed message re-encodes to a frame that
// decodes to the same bytes again.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "common/wire.h"
#include "proto/fwvr.pb.h"

namespace {

// Small enough that the fuzzer reaches the limit with short inputs.
constexpr size_t kFuzzServerFrameBytes = 4096;

[[noreturn]] void fail(const char* what) {
  std::fprintf(stderr, "frame_decoder_fuzzer: %s\n", what);
  std::abort();
}

template <class Message>
void check_round_trip(const Message& m, size_t limit) {
  const std::string body = m.SerializeAsString();
  std::string frame;
  try {
    frame = fwvr::encode_frame(m, limit + 8);
  } catch (const fwvr::ProtocolError&) {
    return;  // a re-serialisation may be longer (repeated fields, defaults): not a decoder fault
  }
  fwvr::FrameDecoder again(limit + 8);
  again.feed(frame.data(), frame.size());
  Message back;
  size_t bytes = 0;
  if (!again.next(back, &bytes)) fail("re-encoded frame not decoded");
  if (bytes != frame.size()) fail("re-encoded frame size differs");
  if (back.SerializeAsString() != body) fail("re-encoded frame decodes to other bytes");
}

template <class Message, class OnMessage>
void run(const uint8_t* data, size_t size, size_t chunk, size_t limit, OnMessage on_message) {
  fwvr::FrameDecoder decoder(limit);
  try {
    for (size_t at = 0; at < size; at += chunk) {
      decoder.feed(data + at, std::min(chunk, size - at));
      Message m;
      size_t bytes = 0;
      while (decoder.next(m, &bytes)) {
        if (bytes > limit + fwvr::kMaxPrefixBytes) fail("frame above the limit accepted");
        check_round_trip(m, limit);
        on_message(m);
      }
    }
  } catch (const fwvr::ProtocolError&) {
    // refused: the session would end here
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const uint8_t mode = data[0];
  const size_t chunk = 1 + (mode >> 1);
  if ((mode & 1) == 0) {
    run<fwvr::v1::ClientMessage>(data + 1, size - 1, chunk, fwvr::kMaxClientFrameBytes,
                                 [](const fwvr::v1::ClientMessage& m) {
                                   if (m.has_open_dataset()) (void)fwvr::valid_dataset_name(m.open_dataset().name());
                                 });
    return 0;
  }
  fwvr::BandAssembler assembler;
  bool have_header = false;
  run<fwvr::v1::ServerMessage>(data + 1, size - 1, chunk, kFuzzServerFrameBytes,
                               [&](const fwvr::v1::ServerMessage& m) {
                                 if (m.has_view_header()) {
                                   assembler.reset(m.view_header());
                                   have_header = true;
                                 } else if (m.has_band() && have_header) {
                                   if (auto band = assembler.add(m.band())) {
                                     if (band->values.size() != fwvr::band_payload_bytes(band->size) / 2)
                                       fail("assembled band of the wrong length");
                                   }
                                 }
                               });
  return 0;
}
