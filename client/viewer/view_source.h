#pragma once
// ViewSource: what the viewer needs from the network, and nothing more. The
// viewer asks for a view (each request supersedes the one in flight) and
// polls for the stages that arrived since; it never blocks on the network.
// Requests are ViewParams (client/view_params.h), the stream client's own
// type. The one implementation is StreamViewSource (stream_view_source.h), the
// adapter over the stream client; keeping the GL loop behind this interface
// keeps it free of protocol details.

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "client/view_params.h"
#include "common/image.h"

namespace fwvr {

// What the source learned at connection time.
struct SourceInfo {
  std::string server;      // "host:port"
  std::string dataset;
  std::array<int, 3> dims{0, 0, 0};
  std::array<double, 3> spacing{1, 1, 1};
  int max_image_size = 0;  // 0 = no limit announced
  int max_levels = 0;      // 0 = no limit announced
  double max_requests_per_second = 0;  // 0 = no limit announced
  int default_image_size = 0;
  double default_pixel_size = 0;
};

// Numbers of one stage, as the stream client measured them.
struct StageStats {
  uint64_t request_id = 0;
  int stage = 0;            // 0 = approximation, s = after the details of level J - s + 1
  int stages = 1;           // stages this request will deliver
  int level = 0;            // finest detail level included (J + 1: the approximation alone), as StageEvent
  bool interacting = false;
  bool final = false;       // last stage of the request
  uint64_t bytes = 0;       // received for this request so far (frames, prefixes included)
  double latency_ms = 0;    // request sent -> stage image ready
  double reconstruct_ms = 0;  // FWR + inverse FFT of this stage
  // Coded views (protocol v3): every refresh is a stage.
  bool coded = false;
  double psnr_db = 0;       // the server's estimate for the bytes decoded
};

struct StageImage {
  uint64_t ticket = 0;      // ViewSource::request's return value for this view
  StageStats stats;
  ViewParams view;          // the request it answers, as sent
  int size = 0;             // M the server used
  double pixel_size = 0;    // s the server used
  Image image;
};

// What arrived since the last poll.
struct SourceUpdate {
  // Oldest first. A stage that arrived just before a newer request was made
  // is still delivered (showing it beats showing nothing on a slow link);
  // the stream client drops bands of requests it has already superseded.
  // Each stage carries the ticket and view of the request it answers, so
  // the late stages of a pipelined view come under their own ticket, and
  // tickets never decrease from one stage to the next.
  std::vector<StageImage> stages;
  std::vector<std::string> notes;  // non-fatal server replies ("rate limited, resent")
};

class ViewSource {
 public:
  virtual ~ViewSource() = default;
  virtual const SourceInfo& info() const = 0;
  // Queues the request; it supersedes every earlier one (requests not yet
  // sent are dropped, the server stops the one in flight). Returns a ticket,
  // increasing from 1, that the stages of this view carry.
  virtual uint64_t request(const ViewParams& request) = 0;
  // Never blocks. Throws fwvr::Error once the link has failed.
  virtual SourceUpdate poll() = 0;
  // True while the newest request has not delivered its final stage.
  virtual bool busy() const = 0;
  // The drag rule: true when the next interacting request may go out now.
  // That is when nothing is open (busy() false), and also, for a pipelined
  // interacting view (ViewParams.pipelined), once its remaining bytes drain
  // in about a round trip (StreamClient::next_view_due): the next request
  // then queues behind it and the round trip is hidden. False while a
  // request is queued but not yet sent.
  virtual bool next_view_due() const { return !busy(); }
};

}  // namespace fwvr
