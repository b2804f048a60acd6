#pragma once
// StreamServer: the progressive streaming daemon (docs/protocol.md) as a
// class with start/stop, so tests and benchmarks run it in-process.
//
// Threads: `io_threads` run one io_context (accept, read, write, timers);
// every session lives on its own strand, so its state needs no locks.
// Slice extraction, FWD and quantisation run on a separate pool of `workers`
// threads (asio::thread_pool): a session has at most one task in that pool
// at a time (compute of its current view, or encoding of its next band), so
// one slow view never stalls another session's I/O, and a client with many
// requests cannot take more than its share of the pool.
//
// Memory: the spectra (shared, read-only), and per session its send queue
// (at most queue_cap_bytes, see server/session.h) and the bands of its one
// current view (bounded by max_image_size).

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "server/dataset_registry.h"
#include "server/server_options.h"

namespace fwvr {

class Session;
struct SessionContext;

class StreamServer {
 public:
  StreamServer(std::shared_ptr<const DatasetRegistry> datasets, StreamServerOptions options);
  ~StreamServer();
  StreamServer(const StreamServer&) = delete;
  StreamServer& operator=(const StreamServer&) = delete;

  // Binds and listens, accepting nothing yet (connections wait in the
  // backlog), so a caller can bind before long preprocessing. Throws
  // fwvr::Error (address in use, a --bind that does not resolve).
  void listen();
  // listen() unless done, then accepts and starts the threads.
  void start();
  // Sends SHUTTING_DOWN to every session, closes them (waiting up to
  // `grace_ms` for the goodbyes to be written), stops every thread. Idempotent;
  // not to be called from a server thread.
  void stop(int grace_ms = 1000);

  uint16_t port() const { return port_; }
  std::string address() const;  // "127.0.0.1:PORT"
  std::vector<SessionStats> session_stats() const;
  // Bytes counted against the memory budget now (queues + compute leases).
  size_t memory_in_use() const;
  size_t session_count() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  uint16_t port_ = 0;
};

}  // namespace fwvr
