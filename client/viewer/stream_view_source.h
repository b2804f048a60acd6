#pragma once
// StreamViewSource: the ViewSource over the stream client
// (client/stream_client.h). StreamClient is synchronous and single-threaded,
// so it lives on a network thread of its own: the constructor connects (hello
// with the viewport) and opens the dataset on the caller's thread, then hands
// the client to the thread. The thread sends the newest queued request (older
// unsent ones are dropped: only the latest view matters), polls the socket in
// 5 ms slices so a new request waits at most that long, copies each stage
// image into the outbox, and resends a request the server rate-limited. The
// window thread only touches the two mutex-guarded queues.
//
// Pipelined drags (ViewParams.pipelined, docs/protocol.md section 6.1): after
// every send and poll the network thread records whether the stream client
// would have the next interacting request go now (StreamClient::
// next_view_due: the view in flight is complete, or its remaining bytes
// drain in about a round trip); next_view_due() reports that for the newest
// ticket. Such a request queues behind the view still arriving, so stages
// are labelled by the request id they answer, not by the newest ticket: the
// kept view's last stages come under its own ticket and view, and a stage
// older than one already delivered is dropped.
//
// Reconnecting (options.retries > 0, fwvr-viewer --retries N): the policy of
// ReconnectingClient (client/reconnecting_client.h), with the same back-off
// and the same errors retried (a lost connection; a server stopping, full,
// timing out or rate-limiting the session), the first connection included.
// When the link fails, the network thread connects again, opens the dataset
// again and asks again for the view in flight (same ticket), each failure
// and the reconnection told in a note for the HUD. A view gets retries + 1
// tries in all, counted from the last view that ended; when they are used
// up, or the error is not retried (wrong token, a certificate that does not
// verify), the link fails as it does with retries 0.

#include <memory>
#include <string>

#include "client/viewer/view_source.h"
#include "common/tls.h"

namespace fwvr {

struct StreamSourceOptions {
  std::string host = "127.0.0.1";
  int port = 0;
  std::string dataset = "phantom";
  std::string token;            // "" = none
  TlsClientOptions tls;         // off: plaintext
  std::string client_name = "fwvr-viewer";
  int viewport_width = 0;       // first viewport, told in the hello
  int viewport_height = 0;
  int retries = 0;              // reconnections per view; 0: the first failure ends the link
};

class StreamViewSource : public ViewSource {
 public:
  // Connects and opens the dataset; throws fwvr::Error naming the server or
  // the dataset when that fails.
  explicit StreamViewSource(const StreamSourceOptions& options);
  ~StreamViewSource() override;

  const SourceInfo& info() const override { return info_; }
  uint64_t request(const ViewParams& request) override;
  SourceUpdate poll() override;
  bool busy() const override;
  bool next_view_due() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  SourceInfo info_;
};

}  // namespace fwvr
