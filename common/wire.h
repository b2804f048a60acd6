#pragma once
// Prefix parser hand-written on purpose: it refuses a length above the cap from the varint itself, before the body buffer exists.
// Wire format of the streaming protocol (docs/protocol.md), without sockets.
//
// A frame is protobuf's length-delimited encoding of one message: a base-128
// varint byte count (little-endian groups of 7 bits, high bit = "more"),
// then that many bytes. Encoding uses protobuf's own delimited helpers.
// Decoding reads the prefix here, one byte at a time, and refuses a length
// above the receiver's maximum as soon as the varint shows it, before any
// buffer for the body exists; only then are exactly `length` bytes parsed.
//
// Errors from the network are ProtocolError: an fwvr::Error with the
// protocol's ErrorCode and whether the session must end (framing errors leave
// the stream unsynchronised, so they are always fatal).

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <utility>
#include <string>
#include <string_view>
#include <vector>

#include "common/error.h"
#include "common/geometry.h"
#include "common/quantised_band.h"
#include "proto/fwvr.pb.h"

namespace google::protobuf {
class MessageLite;
}

namespace fwvr {

// Protocol versions this build speaks (Hello.min_version..max_version).
// 1: one Band message per band. 2: bands may be split into chunks
// (Band.chunk_offset / band_bytes, see BandAssembler). 3: the embedded coded
// stream (CodedPacket), budgets, target PSNR and resume (CacheState). 4: a
// request naming no wavelet gets cdf97 (before: haar), the coded stream's
// best (docs/results.md); the messages are those of version 3. 5: a coded
// view asked for whole (no budget, no target) may come with an open header
// (ViewHeader.stream_open) while the server still codes it; its ViewDone
// carries the stream's length (docs/protocol.md). 6: a coded view may use
// the layout's option bits 1-3 (zero-block cleanup, packed refinement, one
// estimator: 0.60x the encode's instructions, docs/coding.md), the default
// form; a version 3-5 client gets the form without them, which its decoder
// reads (server/coded_view.h, CoderForm). 7: a Haar view's coded details
// may travel less their prediction from the level's approximation (layout
// option bit 4, common/coding/detail_prediction.h), the default form; a
// version 3-6 client gets its form. 8: the same for a spline2 view's details
// (their own predictor); a version-7 client, whose decoder refuses bit 4 on
// spline2, gets them unpredicted.
// fwvr-server's TCP port, and the clients', unless --port says otherwise.
inline constexpr uint16_t kDefaultPort = 7341;
inline constexpr uint32_t kProtocolVersion = 8;
inline constexpr uint32_t kMinProtocolVersion = 1;
inline constexpr uint32_t kFirstChunkedVersion = 2;
inline constexpr uint32_t kFirstCodedVersion = 3;
inline constexpr uint32_t kFirstCdf97DefaultVersion = 4;
inline constexpr uint32_t kFirstStreamedVersion = 5;
inline constexpr uint32_t kFirstFastCoderVersion = 6;
inline constexpr uint32_t kFirstHaarPredictionVersion = 7;
inline constexpr uint32_t kFirstSpline2PredictionVersion = 8;

// Client -> server frames are small (the largest, a ViewRequest, is ~100 bytes).
inline constexpr size_t kMaxClientFrameBytes = 64 * 1024;
// Default limit of a client for server frames (bands): 64 MiB, a J = 0 band of
// M = 4096. The server announces its own maximum in ServerHello.
inline constexpr size_t kDefaultMaxServerFrameBytes = size_t{64} << 20;
// A varint of a 32-bit length has at most 5 bytes; longer is garbage.
inline constexpr int kMaxPrefixBytes = 5;

class ProtocolError : public Error {
 public:
  ProtocolError(v1::ErrorCode code, const std::string& message, bool fatal, uint64_t request_id = 0)
      : Error(message), code_(code), fatal_(fatal), request_id_(request_id) {}
  v1::ErrorCode code() const { return code_; }
  bool fatal() const { return fatal_; }
  uint64_t request_id() const { return request_id_; }

 private:
  v1::ErrorCode code_;
  bool fatal_;
  uint64_t request_id_;
};

// Serialised frame (prefix + body) of `message`, with protobuf's
// SerializeDelimitedToZeroCopyStream. Throws ProtocolError(FRAME_TOO_LARGE,
// fatal) when the frame would exceed `max_frame_bytes` (prefix included).
std::string encode_frame(const google::protobuf::MessageLite& message, size_t max_frame_bytes);
// Frame size of a body of `body_bytes` bytes (prefix included).
size_t frame_size(size_t body_bytes);

// Incremental reader of one length prefix.
class FramePrefixDecoder {
 public:
  explicit FramePrefixDecoder(size_t max_body_bytes) : max_(max_body_bytes) {}
  // Consumes one byte; true when the prefix is complete (length() valid).
  // Throws ProtocolError: FRAME_TOO_LARGE once the value exceeds the maximum,
  // BAD_FRAME for a prefix longer than kMaxPrefixBytes. Both fatal.
  bool feed(uint8_t byte);
  size_t length() const { return value_; }
  bool started() const { return bytes_ > 0; }
  void reset() { value_ = 0, bytes_ = 0, done_ = false; }

 private:
  size_t max_;
  uint64_t value_ = 0;
  int bytes_ = 0;
  bool done_ = false;
};

// Parses a frame body of exactly `size` bytes into `message` (cleared first:
// protobuf parsing merges). Throws ProtocolError(BAD_FRAME, fatal) when the
// bytes are not a valid message.
void parse_frame_body(const void* data, size_t size, google::protobuf::MessageLite& message);

// Buffer-level decoder: feed received bytes, take complete messages out. A
// frame's body buffer is reserved only after its prefix has been checked.
class FrameDecoder {
 public:
  explicit FrameDecoder(size_t max_body_bytes) : prefix_(max_body_bytes) {}
  // Appends bytes; throws ProtocolError on a bad prefix as soon as its bytes arrive.
  void feed(const void* data, size_t size);
  // Parses the next complete frame into `message`; false when none is
  // complete yet. `frame_bytes` (optional) gets the frame's size with prefix.
  bool next(google::protobuf::MessageLite& message, size_t* frame_bytes = nullptr);
  // True while a frame has begun but not ended (a truncated stream at EOF).
  bool mid_frame() const { return prefix_.started() || have_length_; }

 private:
  FramePrefixDecoder prefix_;
  int prefix_bytes_ = 0;
  bool have_length_ = false;
  size_t length_ = 0;
  std::string body_;
  std::deque<std::pair<std::string, size_t>> ready_;  // complete bodies and frame sizes
};

// Dataset names: [A-Za-z0-9_.-]{1,64}, not "." or "..", containing no "..".
// A name is never interpreted as a path.
bool valid_dataset_name(std::string_view name);
// Throws ProtocolError(BAD_NAME, not fatal) naming the rule.
void check_dataset_name(std::string_view name);

// int16 values <-> little-endian bytes (the Band payload).
std::string pack_int16_le(const std::vector<int16_t>& values);
// Throws ProtocolError(BAD_FRAME, fatal) unless bytes.size() == 2 * expected_count.
std::vector<int16_t> unpack_int16_le(std::string_view bytes, size_t expected_count);

// Band sizes (the one owner of these facts; the session's queue accounting
// and plan_view's budget check use them).
// Bytes of the int16 payload of an L x L band: 2 components x L x (L/2 + 1) x 2 bytes.
size_t band_payload_bytes(int size);
// Upper bound of the bytes a Band frame adds to its payload: at most 40 bytes
// of the other fields and tags (chunk_offset and band_bytes included, 17 of
// them), the oneof tag and length in ServerMessage and the frame prefix.
inline constexpr size_t kBandFrameOverheadBytes = 64;
// Frame size of a whole L x L band in one Band message (upper bound, prefix included).
size_t band_frame_bytes_bound(int size);
// Send-queue bytes of an L x L band in frames of at most `chunk_bytes`
// payload bytes (0: one frame): the payload plus kBandFrameOverheadBytes per
// frame (upper bound).
size_t band_queue_bytes_bound(int size, size_t chunk_bytes);

// Band message <-> QuantisedBand. band_from_message checks the level, kind,
// size (even, >= 2, <= max_size), scale and payload length against each
// other (ProtocolError BAD_FRAME, fatal: a server that sends that is broken);
// a band it returns needs no further check on the client.
void band_to_message(const QuantisedBand& band, uint64_t request_id, uint32_t index, v1::Band& out);
QuantisedBand band_from_message(const v1::Band& message, int max_size);

// Protocol version 2: the Band messages of `band`, each with at most
// `chunk_bytes` payload bytes (0 = one message), in order: chunk i carries
// payload bytes [i * chunk_bytes, min((i + 1) * chunk_bytes, total)), with
// chunk_offset and band_bytes set.
std::vector<v1::Band> band_to_chunks(const QuantisedBand& band, uint64_t request_id, uint32_t index,
                                     size_t chunk_bytes);
// Number of chunks of a payload of `payload_bytes` (>= 1; 0 chunk_bytes = 1).
size_t chunk_count(size_t payload_bytes, size_t chunk_bytes);

// Client side: assembles the Band messages of one view into whole bands.
// The server sends the chunks of a band consecutively and in order, bands in
// ViewHeader order (other messages may come between them). Everything is
// checked against the header before it is stored, once (the wire edge of the
// client; the layers behind it assert): the band's fields as
// band_from_message checks them, the band slot (index, level, kind, size),
// each slot at most once, band_bytes == 4 L (L/2 + 1), chunk_offset == bytes
// assembled so far (so out-of-order, overlapping and missing chunks are
// refused), offset + size <= band_bytes, the same scale in every chunk, no
// empty chunk, no band started while another is incomplete. Memory grows
// only with payload bytes received. Violations throw ProtocolError(BAD_FRAME,
// fatal) naming the band and the offsets. A message with band_bytes = 0 is a
// whole band (version 1).
class BandAssembler {
 public:
  // Starts a view: its bands must match `header`; drops any partial band.
  void reset(const v1::ViewHeader& header);
  // Forgets the view (e.g. superseded): partial band and header dropped.
  void clear();
  // Adds one message; returns the band when this message completed it.
  std::optional<QuantisedBand> add(const v1::Band& message);
  // True while a band has begun but not all its chunks have arrived.
  bool partial() const { return have_partial_; }
  // Index of the partial band and the bytes it has (for error messages).
  uint32_t partial_index() const { return index_; }
  size_t partial_bytes() const { return payload_.size(); }

 private:
  std::vector<v1::BandRef> slots_;
  std::vector<bool> done_;
  int max_size_ = 0;
  bool have_partial_ = false;
  uint32_t index_ = 0;
  uint64_t total_ = 0;
  float scale_ = 0;
  std::string payload_;
};

v1::BandKind to_wire(BandKind kind);
BandKind from_wire(v1::BandKind kind);
void to_wire(const Vec3& v, v1::Vec3* out);
Vec3 from_wire(const v1::Vec3& v);

}  // namespace fwvr
