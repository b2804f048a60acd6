#pragma once
// The embedded coded stream of one view (protocol v3, CODING_EMBEDDED): the
// session's link to the coder (common/coding/, server side). A stream is
// deterministic for the view's canonical parameters (stream_key), so a
// session keeps its last one and serves a resumed or repeated request of the
// same view from it without computing again.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "server/packet_schedule.h"
#include "server/view_plan.h"

namespace fwvr {

struct CodedStream {
  uint64_t key = 0;
  std::string coder;                // name and version, as in ViewHeader.coder
  std::string layout;               // coding::serialise_layout, as in ViewHeader.layout
  std::string bytes;                // the whole stream
  std::vector<PacketInfo> packets;  // consecutive ranges of `bytes`, in order
  double encode_ms = 0;
  // False for a prefix (encode_coded_view's code_bytes): `packets` are the
  // whole stream's first ones, ending at or beyond code_bytes.
  bool complete = true;
  uint64_t code_bytes = 0;  // what the prefix was coded for (0 = whole stream)
};

// Bytes a budgeted request needs coded so that the packet selection
// (select_packets) finds the packet beyond its budget that tells STOP_BUDGET
// from the stream's end: held + budget plus two packets.
uint64_t prefix_bytes_for(uint64_t held_bytes, uint64_t byte_budget);

// The two coded forms a session sends (docs/protocol.md, section 3). kV3 is
// the layout of protocol versions 3-5 (lazy refinement, K = 2; layout option
// bits 1-3 off), which every fwvr client since version 3 decodes. kV6 adds
// zero-block cleanup, packed refinement and one estimator (bits 1-3): the same
// coefficients after every step, about 0.6x the encode's instructions and
// 0.99-1.015x the bytes (docs/coding.md); a client built before them refuses
// the bits, so only a version-6 client gets it. kV7 adds Haar prediction
// (bit 4, Haar views only; common/coding/detail_prediction.h): 0.35-0.66x
// kV6's bytes for the same picture of a CT head view (medians, 35-75 dB;
// docs/results.md); a version-7 client gets it. kV8 adds the same bit on
// spline2 views (their predictor); a version-8 client gets it. Views of the
// wavelets a form does not predict have kV6's bytes in it (under another
// stream key).
enum class CoderForm { kV3, kV6, kV7, kV8 };
CoderForm coder_form(uint32_t protocol_version);

// Name and version of a form's coder (ViewHeader.coder, and part of the
// stream key: the two forms of one view are different byte streams).
const std::string& coder_name(CoderForm form);

// Packets of a streamed encode that became final, in stream order: the
// batches of one encode, concatenated, are the whole stream's first packets
// and bytes (protocol v5, docs/protocol.md section 5.2: the header leaves
// with the first batch).
struct CodedBatch {
  std::string layout;               // as CodedStream.layout (the first batch only; empty after)
  uint64_t offset = 0;              // stream offset of bytes[0]: the end of the previous batch
  std::string bytes;                // stream bytes [offset, end of the last packet)
  std::vector<PacketInfo> packets;  // consecutive, the first at `offset`
};
// Called from the encode (the pool thread) with each batch; false stops the
// encode (the stream returned is then a prefix: complete = false,
// code_bytes = 0, its packets those batched). Batches: the first packet at
// once, then 2, 4, ... up to kMaxBatchPackets packets each (a batch is one
// post to the session's strand; 16 packets are ~10 kB, a few ms of coding
// at 512^2), so a cancel stops the encode within one batch.
using CodedBatchSink = std::function<bool(CodedBatch batch)>;
inline constexpr size_t kMaxBatchPackets = 16;

// Encodes the bands of a computed view (plan_view + compute_view). Throws
// fwvr::Error when the coder refuses the bands.
// code_bytes > 0 codes only a prefix of at least that many bytes (an
// interacting request's budget: in the kV6 form the whole stream costs
// 1.6-1.8x the default method's slice at 256², a 2 KB prefix 0.4x,
// docs/coding.md).
// With a sink (code_bytes = 0 only) the whole stream is streamed: the same
// bytes and packets, handed on in batches while the rest is coded; the
// packets after the last batch are only in the returned stream.
std::shared_ptr<const CodedStream> encode_coded_view(const ViewPlan& plan, const ViewComputation& view,
                                                     CoderForm form, uint64_t code_bytes = 0,
                                                     const CodedBatchSink& sink = {});

}  // namespace fwvr
