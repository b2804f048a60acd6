#include "client/reconnecting_client.h"

#include <algorithm>
#include <thread>

#include "common/error.h"
#include "common/tls.h"
#include "common/wire.h"

namespace fwvr {

bool retryable(const std::exception& e) {
  if (const auto* p = dynamic_cast<const ProtocolError*>(&e)) {
    switch (p->code()) {
      case v1::ERROR_SERVER_BUSY:
      case v1::ERROR_SHUTTING_DOWN:
      case v1::ERROR_TIMEOUT:
      case v1::ERROR_SLOW_CONSUMER:
      case v1::ERROR_RATE_LIMITED:
      case v1::ERROR_INTERNAL:
        return true;
      default:
        return false;  // the request itself (or our token, or our version) is wrong
    }
  }
  if (dynamic_cast<const TlsVerifyError*>(&e)) return false;  // the certificate will not change by asking again
  return dynamic_cast<const Error*>(&e) != nullptr;  // connect, send, receive, timeouts
}

std::chrono::duration<double, std::milli> retry_delay(const RetryPolicy& policy, int attempt, std::mt19937& rng) {
  const double base = std::min<double>(static_cast<double>(policy.max_delay.count()),
                                       static_cast<double>(policy.initial_delay.count()) *
                                           static_cast<double>(1u << std::min(attempt, 20)));
  const double jitter = std::uniform_real_distribution<double>(0.5, 1.0)(rng);
  return std::chrono::duration<double, std::milli>(base * jitter);
}

ReconnectingClient::ReconnectingClient(StreamClientOptions options, std::string dataset, RetryPolicy policy,
                                       unsigned seed)
    : options_(std::move(options)), dataset_(std::move(dataset)), policy_(policy), rng_(seed) {
  require(policy_.attempts >= 1, "retry policy: attempts must be >= 1");
  require(policy_.initial_delay.count() >= 0 && policy_.max_delay >= policy_.initial_delay,
          "retry policy: delays must satisfy 0 <= initial <= max");
}

void ReconnectingClient::ensure_connected() {
  if (client_) return;
  auto c = std::make_unique<StreamClient>(options_);
  ++connections_;
  c->connect();
  if (dataset_.empty()) {
    const auto listed = c->list_datasets();
    require(!listed.empty(), "the server serves no datasets");
    dataset_ = listed.front().name();
  }
  c->open_dataset(dataset_);
  client_ = std::move(c);
}

ViewSummary ReconnectingClient::render(const ViewParams& params,
                                       const std::function<void(const StageEvent&)>& on_stage) {
  (void)make_view_request(params, 0);  // the parameters' own checks: never worth a retry
  for (int attempt = 0;; ++attempt) {
    try {
      ensure_connected();
      ViewSummary v = client_->render(params, on_stage);
      if (attempt > 0) ++retried_views_;
      return v;
    } catch (const std::exception& e) {
      client_.reset();  // whatever state the connection was in, the next try starts afresh
      if (!retryable(e)) throw;
      if (attempt + 1 >= policy_.attempts) {
        throw Error("view failed after " + std::to_string(attempt + 1) + " tries: " + e.what());
      }
      std::this_thread::sleep_for(retry_delay(policy_, attempt, rng_));
    }
  }
}

}  // namespace fwvr
