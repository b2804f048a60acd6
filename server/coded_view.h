#pragma once
// The embedded coded stream of one view (protocol v3, CODING_EMBEDDED): the
// session's link to the coder (common/coding/, server side). A stream is
// deterministic for the view's canonical parameters (stream_key), so a
// session keeps its last one and serves a resumed or repeated request of the
// same view from it without computing again.

#include <cstdint>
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
};

// Name and version of the coder this build streams with.
const std::string& coder_name();

// Encodes the bands of a computed view (plan_view + compute_view). Throws
// fwvr::Error when the coder refuses the bands.
std::shared_ptr<const CodedStream> encode_coded_view(const ViewPlan& plan, const ViewComputation& view);

}  // namespace fwvr
