#pragma once
// Session: one client connection of the StreamServer (Asio, C++20 coroutines,
// all state on the session's strand).
//
// Three coroutines share the state: reader (frames in, one message at a time:
// length prefix checked before the body buffer exists, then dispatch), writer
// (send queue out, through the LinkShaper when shaping is on) and watchdog
// (hello / idle / read / goodbye deadlines). With shaping on, a fourth,
// the uplink, delays every client message as the link would (its own
// LinkShaper of the same rate and latency, fed with the time the frame was
// read) before it is handled, so a request's round trip is a real one. A view is a ViewJob: compute
// (slice + FWD) on the worker pool, then one pool task per band (quantise +
// encode), each started only when the band fits under the queue cap, so a
// client that does not read stops production instead of growing the queue.
// With protocol version 2 a band is queued as frames of at most
// options.chunk_bytes payload bytes each, so a superseding request waits for
// at most one chunk on the wire, not a whole band.
// A new request supersedes the current one: its job is flagged, its queued
// frames (chunks) are purged (the frame being written completes; frames are
// never cut; a band left incomplete is discarded by the client), and no
// further band of it is produced.
// Streamed coded views (version 5, a request with no budget and no target
// that no kept stream serves): the pool task that computes and encodes the
// view posts its packets to the strand in batches as they become final
// (server/coded_view.h; the pool hook is called with "coded_batch" before
// each), the first batch sends the header, open (its stream length not
// known yet), and pump() queues packets under the same cap while the task
// codes the rest; the ViewDone carries the stream's length. The task checks
// the job's cancelled flag at every batch, so a superseding request or a
// cancel ends the encode within one batch. Errors: request-level errors
// (ProtocolError, not fatal) get an ErrorReply and the session goes on; every
// other failure, in the reader, a coroutine, a worker-pool task or a handler
// posted back to the strand, ends in fail(): a fatal ErrorReply when the
// socket still works, then close. No exception leaves a handler, so a
// session's failure never reaches io_context::run() (the process).
//
// TLS (common/tls.h): with a server certificate the reader first runs the
// handshake, asynchronously on the strand (other sessions go on), under the
// hello deadline: a client that never completes it is closed at that
// deadline and holds its slot until then, like a client that never sends
// hello. Nothing is written before the handshake has completed (the writer
// waits for it); a refused connection (server busy) gets its error once the
// handshake is done, and an error before that closes the connection.

#include <utility>  // before awaitable.hpp: Boost 1.74 uses std::exchange without it

#include <boost/asio/awaitable.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/thread_pool.hpp>

#include <atomic>
#include <chrono>
#include <deque>
#include <exception>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "common/log.h"
#include "common/tls.h"
#include "common/wire.h"
#include "proto/fwvr.pb.h"
#include "server/dataset_registry.h"
#include "server/hello_throttle.h"
#include "server/link_shaper.h"
#include "server/server_options.h"
#include "server/view_plan.h"

namespace fwvr {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;

// What every session shares: owned by the StreamServer, outlives sessions.
struct SessionContext {
  std::shared_ptr<const DatasetRegistry> datasets;
  StreamServerOptions options;
  asio::thread_pool* pool = nullptr;
  std::shared_ptr<spdlog::logger> server_log;   // "server"
  std::shared_ptr<spdlog::logger> session_log;  // "session"
  std::atomic<bool> stopping{false};
  std::atomic<size_t> memory_used{0};       // queues + compute leases, all sessions
  std::atomic<uint64_t> views_finished{0};  // for the trim timer
  std::shared_ptr<asio::ssl::context> tls;  // null: plaintext
  // Failed hellos per client address (null: no slowdown, e.g. the fuzzer).
  HelloThrottle* hello_throttle = nullptr;
};

struct ViewJob;
struct CodedStream;
struct CodedBatch;

// What one TLS connection holds for its whole life, charged against the
// memory budget (SessionContext::memory_used) from the session's
// construction to its close(): Asio's SSL stream (stream_core's two
// 17 KiB record buffers, the engine's BIO pair with its two 17 KiB
// buffers), OpenSSL's SSL object with its read and write record buffers
// (about 16.7 KiB + 16.6 KiB, kept: SSL_MODE_RELEASE_BUFFERS is off) and
// the session state. Measured on OpenSSL 3.0 and Boost 1.74 (glibc
// mallinfo2 of an in-process server, 200 connections each after hello,
// open and one 64^2 view, the clients in another process): 95,960 bytes of
// heap per TLS session against 11,040 per plaintext one, so 84,920 bytes
// for TLS, rounded up to 85 KiB. A closed session leaves nothing behind
// (1.9 kB per session either way: Asio's recycled handler memory).
inline constexpr size_t kTlsSessionBytes = 85 * 1024;

class Session : public std::enable_shared_from_this<Session> {
 public:
  using Clock = std::chrono::steady_clock;
  using Strand = asio::strand<asio::io_context::executor_type>;

  Session(tcp::socket socket, Strand strand, SessionContext& context, uint64_t id);
  ~Session();

  // Starts the coroutines. With `reject`, sends that fatal error and closes.
  void start(std::optional<v1::ErrorCode> reject = std::nullopt, const std::string& why = {});
  // Thread-safe: ends the session with a fatal error (e.g. SHUTTING_DOWN).
  void shutdown(v1::ErrorCode code, const std::string& message);
  SessionStats stats() const;
  uint64_t id() const { return id_; }

 private:
  struct Frame {
    std::string bytes;
    uint64_t request_id = 0;    // view frames: the request they belong to; 0 = control
    Clock::time_point queued;
  };

  // `self` keeps the session alive for the whole coroutine (a parameter is
  // copied into the frame before co_spawn starts it).
  asio::awaitable<void> reader(std::shared_ptr<Session> self);
  asio::awaitable<void> writer(std::shared_ptr<Session> self);
  asio::awaitable<void> watchdog(std::shared_ptr<Session> self);
  asio::awaitable<void> uplink(std::shared_ptr<Session> self);
  // Reads one frame; returns its size on the wire (prefix included).
  asio::awaitable<size_t> read_message(v1::ClientMessage& message);
  // TLS port, plaintext peer: a plaintext ErrorReply saying so, then close.
  asio::awaitable<void> answer_plaintext_peer();
  // handle() with the reader's error path (a fatal error ends the session).
  void handle_delayed(const v1::ClientMessage& message);
  asio::awaitable<void> write_shaped(const std::string& bytes, Clock::time_point queued);

  void handle(const v1::ClientMessage& message);
  void on_hello(const v1::Hello& hello);
  Clock::duration hello_delay() const;  // HelloThrottle's wait for this address (0: none)
  void on_list();
  void on_open(const v1::OpenDataset& open);
  void on_view(const v1::ViewRequest& request);
  void on_cancel(const v1::Cancel& cancel);

  // Producer: starts the next pool task of the current job when allowed.
  void pump();
  void on_computed(const std::shared_ptr<ViewJob>& job);
  // The part of on_computed and on_coded_computed that decides whether a
  // finished task's result is used: false after giving back the result and
  // the lease of a stale job, or after reporting a failed computation.
  bool take_computed(const std::shared_ptr<ViewJob>& job);
  // CODING_EMBEDDED: compute + encode on the pool (or reuse last_stream_),
  // then queue the selected packets.
  void pump_coded(const std::shared_ptr<ViewJob>& job);
  void on_coded_computed(const std::shared_ptr<ViewJob>& job, std::shared_ptr<const CodedStream> stream);
  // A streamed view's batch of final packets (server/coded_view.h CodedBatch).
  void on_coded_batch(const std::shared_ptr<ViewJob>& job, CodedBatch batch);
  // Queues the job's selected packets while they fit; true when all are queued.
  bool queue_packets(ViewJob& job);
  void start_stream(ViewJob& job, std::shared_ptr<const CodedStream> stream);
  v1::ServerMessage view_header(const ViewJob& job) const;
  void on_band_encoded(const std::shared_ptr<ViewJob>& job, std::vector<std::string> frames, double ms);
  void finish_view(ViewJob& job, bool cancelled);

  // Queue: control frames must fit under the cap, else the session ends with
  // SLOW_CONSUMER (enqueue returns false; it never throws, so no caller on a
  // strand handler can let an exception out); bands are only produced when
  // they fit under cap - control reserve.
  bool enqueue(const v1::ServerMessage& message, uint64_t request_id);
  void push_frame(std::string frame, uint64_t request_id);
  std::string slow_consumer_message() const;
  void purge_view_frames();
  v1::ServerMessage error_message(const ProtocolError& error);  // logs it too
  void send_error(const ProtocolError& error);
  // The one way out: queues the fatal goodbye (in place of everything not yet
  // being written), then the writer half-closes and the reader lingers.
  void fail(v1::ErrorCode code, const std::string& message, uint64_t request_id = 0);
  // Every handler run on the strand goes through guarded(): an exception that
  // escapes it ends this session (ERROR_INTERNAL), never io_context::run().
  void on_handler_exception(std::exception_ptr e, const char* where);
  template <class F>
  auto guarded(F f) {
    return [self = shared_from_this(), f = std::move(f)]() mutable {
      try {
        f();
      } catch (...) {
        self->on_handler_exception(std::current_exception(), "handler");
      }
    };
  }
  void close();
  void log_view(const ViewJob& job, const char* outcome);
  // A warning or error line of this session ("session ID PEER: text"),
  // rate-limited by log_limit_ (what a client can provoke at will).
  void log_problem(LogLevel level, const std::string& text);
  void log_suppressed(std::uint64_t count);

  Transport transport_;
  Strand strand_;
  SessionContext& ctx_;
  const uint64_t id_;
  std::string peer_;
  LogRateLimit log_limit_;
  asio::steady_timer wake_;       // writer: queue became non-empty
  asio::steady_timer shape_timer_;
  asio::steady_timer watchdog_timer_;
  std::optional<LinkShaper> shaper_;
  // Uplink emulation (shaping on): messages read, each with the time the
  // shaper lets it arrive, handled in order by uplink().
  std::optional<LinkShaper> uplink_shaper_;
  std::deque<std::pair<v1::ClientMessage, Clock::time_point>> inbox_;
  asio::steady_timer uplink_timer_;

  // TLS: false until the handshake has completed (true at once without TLS).
  bool transport_ready_ = true;
  std::optional<std::pair<v1::ErrorCode, std::string>> pending_reject_;  // sent after the handshake
  // A hello from an address with failed hellos behind it is handled after
  // the throttle's delay, whatever its token (else a guesser would learn
  // from a fast answer that it guessed right); the reader waits on this
  // timer meanwhile, reading nothing more.
  asio::steady_timer hello_timer_;

  // Reader state.
  std::string body_;
  bool hello_done_ = false;
  uint32_t version_ = 0;
  size_t chunk_bytes_ = 0;        // band payload bytes per frame; 0 = whole bands (version 1)
  int viewport_ = 0;              // max(width, height) from Hello, 0 = unknown
  const Dataset* dataset_ = nullptr;
  uint64_t last_request_id_ = 0;
  double request_tokens_ = 0;
  Clock::time_point request_tokens_at_;

  // Deadlines (watchdog).
  Clock::time_point last_activity_;
  Clock::time_point frame_deadline_ = Clock::time_point::max();  // hello or mid-frame
  Clock::time_point goodbye_deadline_ = Clock::time_point::max();

  // Send queue.
  std::deque<Frame> queue_;
  size_t queued_bytes_ = 0;       // queue_ + the frame being written
  size_t band_budget_ = 0;

  // Current view.
  std::shared_ptr<ViewJob> job_;
  // The last embedded stream encoded (kept for resume: a request with the
  // same key is served from it without computing again).
  std::shared_ptr<const CodedStream> last_stream_;
  // The view whose queued frames the last request kept (after_current): its
  // frames are not stale. 0: none.
  uint64_t kept_view_id_ = 0;
  // Frames of superseded views written since the last accepted request.
  uint64_t stale_bytes_run_ = 0;
  uint64_t stale_frames_run_ = 0;
  bool producing_ = false;        // a pool task of this session is in flight

  bool read_closed_ = false;      // the client half-closed after hello: finish, then close
  bool closing_ = false;          // fatal error queued: write it, then close
  bool closed_ = false;

  void note_queued();             // stat_queued_ and the server's memory_used follow queued_bytes_
  size_t queued_reported_ = 0;
  std::atomic<size_t> stat_queued_{0};
  std::atomic<size_t> stat_peak_{0};
  std::atomic<uint64_t> stat_written_{0};
  std::atomic<uint64_t> stat_views_{0};
  std::atomic<uint64_t> stat_stale_bytes_{0};
  std::atomic<uint64_t> stat_stale_frames_{0};
  std::atomic<bool> stat_open_{true};
  std::atomic<bool> stat_refused_{false};
  std::atomic<bool> stat_read_closed_{false};
  std::string address_;           // peer IP address, for the per-address cap
  size_t tls_charge_ = 0;         // kTlsSessionBytes when TLS, given back by close()
  Clock::time_point first_view_deadline_ = Clock::time_point::max();
};

}  // namespace fwvr
