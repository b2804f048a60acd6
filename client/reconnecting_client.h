#pragma once
// ReconnectingClient: a StreamClient that survives the loss of its server,
// for clients behind a load balancer (docs/operations.md, HAProxy): when the
// connection fails (reset, closed, timed out) or the server says it is
// stopping or full, it connects again after a back-off, opens the same
// dataset and asks for the view again from the start; any other error reply
// (a bad request, an unknown dataset, an unauthorised token) or a failed TLS
// certificate check (TlsVerifyError) is the caller's and is thrown at once,
// since asking again cannot change it.
//
// Back-off: attempt a (0-based) waits min(max_delay, initial_delay 2^a)
// scaled by a uniform factor in [0.5, 1) (jitter, so that the clients of a
// replica that died do not all return in the same millisecond). A view gets
// `attempts` tries in all; the last failure is rethrown with the number of
// tries in its message.

#include <chrono>
#include <functional>
#include <memory>
#include <random>
#include <string>

#include "client/stream_client.h"

namespace fwvr {

struct RetryPolicy {
  int attempts = 6;
  std::chrono::milliseconds initial_delay{50};
  std::chrono::milliseconds max_delay{2000};
};

class ReconnectingClient {
 public:
  // `dataset` "": the first one the server lists (looked up on the first connection).
  ReconnectingClient(StreamClientOptions options, std::string dataset, RetryPolicy policy = {},
                     unsigned seed = std::random_device{}());

  // The whole view, reconnecting as above. Throws fwvr::Error.
  ViewSummary render(const ViewParams& params, const std::function<void(const StageEvent&)>& on_stage = {});

  // The dataset's name ("" until the first connection when none was given).
  const std::string& dataset() const { return dataset_; }
  // Connections made so far (1 after the first view without a failure).
  int connections() const { return connections_; }
  // Views that needed more than one try.
  int retried_views() const { return retried_views_; }

 private:
  void ensure_connected();

  StreamClientOptions options_;
  std::string dataset_;
  RetryPolicy policy_;
  std::mt19937 rng_;
  std::unique_ptr<StreamClient> client_;
  int connections_ = 0;
  int retried_views_ = 0;
};

// True when `e` (thrown by StreamClient) may go away on another connection:
// a transport failure or a server that is stopping, full or timed us out.
bool retryable(const std::exception& e);

// The wait after failed try `attempt` (0-based): min(max_delay,
// initial_delay 2^attempt) x U[0.5, 1), U drawn from `rng`. Shared by
// ReconnectingClient and the viewer's link (client/viewer/stream_view_source.h).
std::chrono::duration<double, std::milli> retry_delay(const RetryPolicy& policy, int attempt, std::mt19937& rng);

}  // namespace fwvr
