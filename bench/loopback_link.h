#pragma once
// The loopback pair the slow-link benches measure: an in-process
// StreamServer on 127.0.0.1 (ephemeral port, logs off) whose LinkShaper is
// set to `kbps` / `latency_ms` (0 / 0: unshaped), and one StreamClient
// connected to it with a dataset open. Both are closed on destruction.

#include <chrono>
#include <memory>
#include <string>
#include <utility>

#include "client/stream_client.h"
#include "server/dataset_registry.h"
#include "server/stream_server.h"

namespace fwvr::bench {

inline StreamServerOptions quiet_server_options(double kbps = 0, double latency_ms = 0) {
  StreamServerOptions o;
  o.log_level = LogLevel::off;
  o.link.kbps = kbps;
  o.link.latency_ms = latency_ms;
  return o;
}

class LoopbackLink {
 public:
  // `client`: the client's options but for port and timeout (e.g. refresh_ms).
  LoopbackLink(std::shared_ptr<const DatasetRegistry> registry, const StreamServerOptions& options,
               std::chrono::milliseconds timeout = StreamClientOptions{}.timeout,
               const std::string& dataset = "phantom", StreamClientOptions client = {})
      : server_(std::move(registry), options), client_(started(server_, timeout, std::move(client))) {
    client_.connect();
    client_.open_dataset(dataset);
  }
  ~LoopbackLink() {
    try {
      client_.close();
      server_.stop();
    } catch (...) {  // a bench run is over either way
    }
  }
  LoopbackLink(const LoopbackLink&) = delete;
  LoopbackLink& operator=(const LoopbackLink&) = delete;

  StreamServer& server() { return server_; }
  StreamClient& client() { return client_; }

 private:
  static StreamClientOptions started(StreamServer& server, std::chrono::milliseconds timeout,
                                     StreamClientOptions co) {
    server.start();
    co.port = server.port();
    co.timeout = timeout;
    return co;
  }

  StreamServer server_;  // declared first: started before the client is made
  StreamClient client_;
};

}  // namespace fwvr::bench
