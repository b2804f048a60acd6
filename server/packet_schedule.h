#pragma once
// Which packets of a view's embedded stream a request sends (protocol v3,
// docs/protocol.md section 5.2): the cache model, the byte budget, the target
// PSNR and the default budget of interacting requests. Pure functions, no
// I/O, so the rules are tested on their own.
//
// A stream is a sequence of packets p_0, p_1, ... covering consecutive byte
// ranges [o_i, o_i + n_i) with o_0 = 0; after p_i the stream decodes to the
// server's estimate e_i dB (non-decreasing). For a request holding the first
// H bytes of the same stream (H clamped to the stream's length), with budget
// B (0 = none) and target T dB (0 = none):
//   first = the first i with o_i + n_i > H (the client trims bytes it holds
//           when H falls inside a packet; clients that keep whole packets
//           never do);
//   nothing is sent when T > 0 and the held prefix already reaches T
//           (e_{first-1} >= T);
//   packets first, first + 1, ... are sent while the payload sent stays
//           <= B, the first one always (a budget below one packet still
//           makes progress), and up to and including the first packet with
//           e_i >= T.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "proto/fwvr.pb.h"
#include "server/view_plan.h"

namespace fwvr {

struct PacketInfo {
  uint64_t offset = 0;
  uint32_t size = 0;
  uint64_t steps = 0;  // schedule steps decodable with bytes [0, offset + size)
  float psnr_db = 0;
};

struct PacketRange {
  size_t first = 0;            // first packet to send
  size_t end = 0;              // one past the last; first == end: nothing to send
  uint64_t resume_offset = 0;  // o_first (the stream length when nothing is left)
  uint64_t stop_offset = 0;    // end of the last packet sent (resume_offset when none)
  v1::StopReason stop = v1::STOP_END;
};

PacketRange select_packets(const std::vector<PacketInfo>& packets, uint64_t held_bytes, uint64_t byte_budget,
                           double target_psnr_db);

// Default budget of an interacting request (ViewRequest.byte_budget = 0).
// With the client's measured rate R (bytes/s), frame interval F and round
// trip T (ms): one picture per F with one request in flight costs T + bytes / R,
// so the bytes may take F - T, but at least F / 2 (a round trip longer than
// the interval cannot be hidden by sending less):
//   budget = R * max(F - T, F / 2) / 1000, at least 256 bytes.
// Without R and F: `server_default`.
uint64_t interacting_budget(const v1::ViewRequest& request, uint64_t server_default);

// Checks the version-3 numbers of a request (rates, intervals, target):
// finite and >= 0, target <= 200 dB. Throws ProtocolError(BAD_REQUEST, not fatal).
void check_rate_fields(const v1::ViewRequest& request);

// Key of a planned view's embedded stream: 64-bit FNV-1a of its canonical
// parameters (dataset name, dims, spacing, value range, the exact bits of
// d, u, v and s, M, J, finest level, wavelet, kernel) and the coder's name.
// Two requests with equal keys get byte-identical streams.
uint64_t stream_key(const ViewPlan& plan, const std::string& coder);

}  // namespace fwvr
