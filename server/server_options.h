#pragma once
// The options of a StreamServer and the counters of its sessions: what the
// server (server/stream_server.h) and each session (server/session.h) share,
// in a header of its own so that session.h need not include stream_server.h.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>

#include "common/log.h"
#include "server/hello_throttle.h"
#include "server/link_shaper.h"

namespace fwvr {

struct StreamServerOptions {
  std::string bind = "127.0.0.1";  // address to listen on
  uint16_t port = 0;               // 0: ephemeral (see StreamServer::port())
  int io_threads = 1;
  int workers = 0;                 // compute pool threads; 0: hardware concurrency
  int job_threads = 1;             // threads per slice extraction (parallel_for)
  int max_sessions = 64;
  int max_sessions_per_address = 32;  // sessions from one client IP address (refused ones never count)
  std::string token;               // required in Hello when not empty
  // TLS (common/tls.h, docs/protocol.md): PEM certificate chain and private
  // key, both or neither (plaintext).
  std::string tls_cert_file;
  std::string tls_key_file;
  // Without TLS a token travels in clear text: a server with a token and no
  // TLS refuses to start (fwvr::Error) unless this is set.
  bool allow_plaintext_token = false;
  // Failed hellos (wrong token) slow down per client address.
  HelloThrottleOptions hello_throttle;
  std::string server_name = "fwvr-server";

  // Limits (untrusted input).
  int max_image_size = 2048;       // M
  int max_levels = 8;              // J
  size_t queue_cap_bytes = size_t{8} << 20;  // per-session send queue, all frames
  size_t control_reserve_bytes = 16 * 1024;  // part of the cap kept for non-band frames
  // Largest band payload per Band message (protocol version 2; version-1
  // clients get whole bands). A superseding request waits for at most the
  // one chunk being written: 4096 bytes = 0.26 s at 128 kbit/s, 33 ms at
  // 1 Mbit/s, for ~30 bytes (0.7 %) of overhead per chunk. 0: whole bands.
  size_t chunk_bytes = 4096;
  // Protocol v3: payload budget of an interacting coded request that names
  // none and does not give its link rate and frame interval (1024 bytes =
  // 64 ms at 128 kbit/s: 8 pictures a second with a 50 ms round trip).
  uint64_t interacting_budget_bytes = 1024;
  double max_requests_per_second = 100;      // view requests, token bucket ...
  double request_burst = 50;                 // ... of this depth
  double hello_timeout_s = 10;     // connect -> hello
  double idle_timeout_s = 300;     // no message read and no byte written
  double read_timeout_s = 10;      // first byte of a frame -> its last byte
  double first_view_timeout_s = 30;  // hello -> first view request (a session must use its slot)

  // Memory budget of the whole server in bytes (0: none): every session's
  // send queue and every view's compute buffers (estimate: 3 x the slice,
  // M (M/2 + 1) complex floats, for the slice, the bands and their frames)
  // count against it; a view that would pass it is refused (RATE_LIMITED,
  // not fatal, "memory budget" in the message) and can be retried.
  size_t memory_budget_bytes = 0;
  // Seconds between malloc_trim(0) calls while views have finished since the
  // last one (glibc keeps freed memory otherwise); 0: never.
  double trim_interval_s = 2;

  LinkShape link;                  // per-connection shaping of the bytes sent
  int socket_send_buffer = 0;      // SO_SNDBUF of accepted sockets; 0: OS default
  // Logging (common/log.h): the loggers "server" (accept failures) and
  // "session" (info: one line per view; warning: errors sent to a client,
  // read errors; error: internal failures) write to log_sink (null: stderr)
  // at log_level and above. fwvr-server --quiet is LogLevel::warn.
  LogLevel log_level = LogLevel::info;
  spdlog::sink_ptr log_sink;
  // Per session, at most session_log_lines warning/error lines per window of
  // session_log_interval_s; the rest are counted and reported in one
  // "suppressed K" line (with the next line let through, or at close).
  int session_log_lines = 10;
  double session_log_interval_s = 10;
  // Test seam (fault injection, never set by fwvr-server): called in the
  // worker pool at the start of each task of a view, with stage "compute" or
  // "band", and before each batch of packets a streamed coded view (protocol
  // v5, open header) posts, with stage "coded_batch"; and the request id. It
  // may block; an exception it throws is that task's failure, handled like a
  // real one.
  std::function<void(const char* stage, uint64_t request_id)> pool_hook;
};

// Per-session counters, readable from any thread (tests, benchmarks).
struct SessionStats {
  uint64_t id = 0;
  size_t queued_bytes = 0;        // frames queued or being written
  size_t peak_queued_bytes = 0;
  uint64_t bytes_written = 0;
  uint64_t views_completed = 0;
  // Largest run of bytes / frames of superseded views written after the
  // request that superseded them was handled (the one frame being written,
  // when frames are never cut).
  uint64_t max_stale_bytes = 0;
  uint64_t max_stale_frames = 0;
  bool open = false;
  bool refused = false;           // started with a fatal error (busy): holds no slot
  bool read_closed = false;       // the client half-closed and the session has read that end of stream
  std::string address;            // client IP address
};

}  // namespace fwvr
