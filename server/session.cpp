#include "server/session.h"

#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/redirect_error.hpp>
#include <boost/asio/use_awaitable.hpp>
#include <boost/asio/write.hpp>

#include <algorithm>
#include <cinttypes>
#include <cstdio>

#include "common/timing.h"
#include "common/wire.h"
#include "server/coded_view.h"
#include "server/packet_schedule.h"
#include "server/quantiser.h"

namespace fwvr {

// One view request from acceptance to its ViewDone. Written by the pool task
// that owns it at the time (compute, then one band at a time) and read on the
// strand after that task's completion is posted back, so the post orders
// every access; `cancelled` alone is read by running pool tasks.
// Bytes of the server's memory budget held by one view's compute buffers;
// given back when the view's result is dropped or the job destroyed.
struct MemoryLease {
  std::atomic<size_t>* pool = nullptr;
  size_t bytes = 0;
  void release() {
    if (pool && bytes) pool->fetch_sub(bytes);
    bytes = 0;
  }
  ~MemoryLease() { release(); }
};

struct ViewJob {
  ViewPlan plan;
  MemoryLease lease;
  Session::Clock::time_point received;
  std::atomic<bool> cancelled{false};
  bool computed = false;
  bool finished = false;
  bool cancel_answered = false;  // ViewDone(cancelled) queued: a second cancel is UNKNOWN_REQUEST
  std::optional<ViewComputation> result;
  std::string error;          // a pool task's exception, reported on the strand
  size_t next_band = 0;
  double quantise_ms = 0;
  uint64_t bytes_sent = 0;    // header and band frames queued
  uint32_t bands_sent = 0;
  // CODING_EMBEDDED: the stream (computed and encoded by one pool task, or
  // the session's last one when the key matches), the request's limits and
  // the packets they select.
  bool coded = false;
  uint64_t key = 0;
  uint64_t held_bytes = 0;    // the client's CacheState, when its key matches
  uint64_t byte_budget = 0;
  double target_psnr_db = 0;
  bool compact_header = false;  // ViewRequest.compact_header
  std::shared_ptr<const CodedStream> stream;
  PacketRange range;
  size_t next_packet = 0;
  uint32_t packets_sent = 0;
  // Streamed (version 5): the pool task posts batches of packets while it
  // codes. `growing` is the stream so far (job.stream points to it until the
  // whole one arrives); open_header: the header left before the end.
  bool streaming = false;     // batches arrive and the task is still coding
  bool open_header = false;
  bool header_sent = false;
  std::shared_ptr<CodedStream> growing;
};

namespace {

using Clock = Session::Clock;

Clock::duration seconds(double s) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

bool constant_time_equal(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

bool is_disconnect(const boost::system::error_code& ec) {
  return tls_peer_closed(ec) || ec == asio::error::connection_reset ||
         ec == asio::error::operation_aborted || ec == asio::error::broken_pipe ||
         ec == asio::error::bad_descriptor;
}

}  // namespace

Session::Session(tcp::socket socket, Strand strand, SessionContext& context, uint64_t id)
    : transport_(context.tls ? Transport(std::move(socket), *context.tls) : Transport(std::move(socket))),
      strand_(std::move(strand)),
      ctx_(context),
      id_(id),
      log_limit_(context.options.session_log_lines,
                 std::chrono::duration_cast<Clock::duration>(
                     std::chrono::duration<double>(context.options.session_log_interval_s))),
      wake_(strand_),
      shape_timer_(strand_),
      watchdog_timer_(strand_),
      uplink_timer_(strand_),
      hello_timer_(strand_) {
  transport_ready_ = !transport_.tls();
  if (transport_.tls()) {
    tls_charge_ = kTlsSessionBytes;
    ctx_.memory_used.fetch_add(tls_charge_);
  }
  tcp::socket& sock = transport_.socket();
  boost::system::error_code ec;
  const auto ep = sock.remote_endpoint(ec);
  address_ = ec ? std::string("?") : ep.address().to_string();
  peer_ = ec ? std::string("?") : address_ + ":" + std::to_string(ep.port());
  sock.set_option(tcp::no_delay(true), ec);
  if (ctx_.options.socket_send_buffer > 0) {
    sock.set_option(asio::socket_base::send_buffer_size(ctx_.options.socket_send_buffer), ec);
  }
  if (ctx_.options.link.active()) {
    shaper_.emplace(ctx_.options.link);
    uplink_shaper_.emplace(ctx_.options.link);
  }
  const auto& o = ctx_.options;
  band_budget_ = o.queue_cap_bytes - std::min(o.queue_cap_bytes, o.control_reserve_bytes);
  request_tokens_ = o.request_burst;
  request_tokens_at_ = last_activity_ = Clock::now();
  frame_deadline_ = last_activity_ + seconds(o.hello_timeout_s);
}

Session::~Session() = default;

void Session::start(std::optional<v1::ErrorCode> reject, const std::string& why) {
  auto self = shared_from_this();
  if (reject) stat_refused_ = true;
  asio::dispatch(strand_, guarded([self, reject, why] {
    if (reject && self->transport_ready_) self->fail(*reject, why);
    if (reject && !self->transport_ready_) self->pending_reject_.emplace(*reject, why);
    // A coroutine's escaping exception arrives here, on the strand.
    const auto ended = [self](std::exception_ptr e) {
      if (e) self->on_handler_exception(e, "coroutine");
    };
    asio::co_spawn(self->strand_, self->reader(self), ended);
    asio::co_spawn(self->strand_, self->writer(self), ended);
    asio::co_spawn(self->strand_, self->watchdog(self), ended);
    if (self->uplink_shaper_) asio::co_spawn(self->strand_, self->uplink(self), ended);
  }));
}

void Session::shutdown(v1::ErrorCode code, const std::string& message) {
  auto self = shared_from_this();
  asio::post(strand_, guarded([self, code, message] { self->fail(code, message); }));
}

SessionStats Session::stats() const {
  SessionStats s;
  s.id = id_;
  s.queued_bytes = stat_queued_.load();
  s.peak_queued_bytes = stat_peak_.load();
  s.bytes_written = stat_written_.load();
  s.views_completed = stat_views_.load();
  s.max_stale_bytes = stat_stale_bytes_.load();
  s.max_stale_frames = stat_stale_frames_.load();
  s.open = stat_open_.load();
  s.refused = stat_refused_.load();
  s.read_closed = stat_read_closed_.load();
  s.address = address_;
  return s;
}

// ------------------------------------------------------------------ reading

asio::awaitable<size_t> Session::read_message(v1::ClientMessage& message) {
  FramePrefixDecoder prefix(kMaxClientFrameBytes);
  uint8_t byte = 0;
  bool first = true;
  do {
    co_await asio::async_read(transport_, asio::buffer(&byte, 1), asio::use_awaitable);
    if (first && hello_done_) {
      frame_deadline_ = Clock::now() + seconds(ctx_.options.read_timeout_s);
      watchdog_timer_.cancel();  // re-arm at the (earlier) frame deadline
    }
    first = false;
  } while (!prefix.feed(byte));
  body_.resize(prefix.length());
  if (!body_.empty()) co_await asio::async_read(transport_, asio::buffer(body_), asio::use_awaitable);
  if (hello_done_) frame_deadline_ = Clock::time_point::max();
  parse_frame_body(body_.data(), body_.size(), message);
  co_return frame_size(body_.size());
}

asio::awaitable<void> Session::reader(std::shared_ptr<Session> self) {
  (void)self;
  if (transport_.tls()) {
    // Under the hello deadline (frame_deadline_): the watchdog closes the
    // socket, which ends the handshake with an error.
    boost::system::error_code ec;
    co_await transport_.async_handshake(asio::ssl::stream_base::server, asio::redirect_error(asio::use_awaitable, ec));
    if (ec || closed_) {
      if (!closed_) {
        log_problem(LogLevel::warn, "TLS handshake failed: " + describe_tls_failure(ec, nullptr));
        if (peer_not_tls(ec)) co_await answer_plaintext_peer();
      }
      close();
      co_return;
    }
    transport_ready_ = true;
    wake_.cancel();  // the writer may start
    if (pending_reject_) fail(pending_reject_->first, pending_reject_->second);
  }
  bool peer_gone = false;
  bool half_closed = false;
  try {
    v1::ClientMessage message;
    while (!closing_ && !closed_) {
      const size_t frame_bytes = co_await read_message(message);
      if (closing_ || closed_) break;
      last_activity_ = Clock::now();
      if (message.has_hello() && !hello_done_) {
        const auto delay = hello_delay();
        if (delay > Clock::duration::zero()) {
          frame_deadline_ = Clock::time_point::max();  // the hello has arrived; the wait is bounded by the throttle's cap
          watchdog_timer_.cancel();
          hello_timer_.expires_after(delay);
          boost::system::error_code ec;
          co_await hello_timer_.async_wait(asio::redirect_error(asio::use_awaitable, ec));
          if (closing_ || closed_) break;
        }
      }
      if (!uplink_shaper_) {
        handle(message);
        continue;
      }
      // The frame's last byte arrives once the whole frame has crossed the
      // emulated uplink: schedule it in chunks the shaper accepts.
      Clock::time_point due = last_activity_;
      for (size_t left = frame_bytes; left > 0;) {
        const size_t n = std::min(left, uplink_shaper_->chunk_bytes());
        due = uplink_shaper_->schedule(n, last_activity_);
        left -= n;
      }
      inbox_.emplace_back(message, due);
      uplink_timer_.cancel();
    }
  } catch (const ProtocolError& e) {
    fail(e.code(), e.what(), e.request_id());
  } catch (const boost::system::system_error& e) {
    peer_gone = true;
    // Half-close after hello: the client has sent all it will send; the
    // writer finishes what it asked for, then closes (docs/protocol.md).
    half_closed = e.code() == asio::error::eof && hello_done_ && !closing_ && !closed_;  // TLS: close_notify
    if (!closing_ && !closed_ && !is_disconnect(e.code())) log_problem(LogLevel::warn, "read error: " + e.code().message());
  } catch (const std::exception& e) {
    fail(v1::ERROR_INTERNAL, e.what());
  }
  if (half_closed) {
    read_closed_ = true;
    stat_read_closed_ = true;
    wake_.cancel();
    co_return;
  }
  // Lingering close: after a fatal error, keep reading (and discarding) until
  // the peer closes or the goodbye deadline passes. Closing with unread bytes
  // would make the kernel answer with a reset, which can destroy the error
  // reply before the client reads it.
  if (!peer_gone) {
    char sink[2048];
    while (!closed_) {
      boost::system::error_code ec;
      co_await transport_.async_read_some(asio::buffer(sink), asio::redirect_error(asio::use_awaitable, ec));
      if (ec) break;
    }
  }
  close();
}

asio::awaitable<void> Session::answer_plaintext_peer() {
  // A plaintext fwvr client reads this as a fatal ErrorReply; anything else
  // just gets a few bytes before the close. The drain after the half-close
  // keeps the kernel from resetting the connection (and destroying the
  // reply) while the peer's bytes are unread; the watchdog ends it at the
  // goodbye deadline.
  v1::ServerMessage m;
  auto* e = m.mutable_error();
  e->set_code(v1::ERROR_PROTOCOL_STATE);
  e->set_message("this port speaks TLS: connect with TLS (fwvr-client --tls)");
  e->set_fatal(true);
  const std::string frame = encode_frame(m, kMaxClientFrameBytes);
  closing_ = true;
  goodbye_deadline_ = Clock::now() + std::chrono::seconds(2);
  watchdog_timer_.cancel();
  tcp::socket& sock = transport_.socket();
  boost::system::error_code ec;
  co_await asio::async_write(sock, asio::buffer(frame), asio::redirect_error(asio::use_awaitable, ec));
  if (ec || closed_) co_return;
  sock.shutdown(tcp::socket::shutdown_send, ec);
  char sink[512];
  while (!closed_ && !ec) co_await sock.async_read_some(asio::buffer(sink), asio::redirect_error(asio::use_awaitable, ec));
}

asio::awaitable<void> Session::uplink(std::shared_ptr<Session> self) {
  (void)self;
  while (!closed_) {
    boost::system::error_code ec;
    if (inbox_.empty() || inbox_.front().second > Clock::now()) {
      uplink_timer_.expires_at(inbox_.empty() ? Clock::time_point::max() : inbox_.front().second);
      co_await uplink_timer_.async_wait(asio::redirect_error(asio::use_awaitable, ec));
      continue;
    }
    const v1::ClientMessage message = std::move(inbox_.front().first);
    inbox_.pop_front();
    if (!closing_) handle_delayed(message);
  }
}

void Session::handle_delayed(const v1::ClientMessage& message) {
  try {
    handle(message);
  } catch (const ProtocolError& e) {
    fail(e.code(), e.what(), e.request_id());
  } catch (const std::exception& e) {
    fail(v1::ERROR_INTERNAL, e.what());
  }
}

void Session::handle(const v1::ClientMessage& message) {
  try {
    if (message.body_case() == v1::ClientMessage::BODY_NOT_SET) {
      // Before the state check: an empty frame is undecodable whatever the state.
      throw ProtocolError(v1::ERROR_BAD_FRAME, "message without a body (unknown message type?)", true);
    }
    if (!hello_done_ && message.body_case() != v1::ClientMessage::kHello) {
      throw ProtocolError(v1::ERROR_PROTOCOL_STATE, "the first message must be hello", true);
    }
    switch (message.body_case()) {
      case v1::ClientMessage::kHello: on_hello(message.hello()); break;
      case v1::ClientMessage::kListDatasets: on_list(); break;
      case v1::ClientMessage::kOpenDataset: on_open(message.open_dataset()); break;
      case v1::ClientMessage::kViewRequest: on_view(message.view_request()); break;
      case v1::ClientMessage::kCancel: on_cancel(message.cancel()); break;
      case v1::ClientMessage::BODY_NOT_SET: break;  // refused above
    }
  } catch (const ProtocolError& e) {
    if (e.fatal()) throw;
    send_error(e);
  }
}

Session::Clock::duration Session::hello_delay() const {
  if (!ctx_.hello_throttle || ctx_.options.token.empty()) return Clock::duration::zero();
  return ctx_.hello_throttle->delay(address_, Clock::now());
}

void Session::on_hello(const v1::Hello& hello) {
  if (hello_done_) throw ProtocolError(v1::ERROR_PROTOCOL_STATE, "hello sent twice", true);
  const uint32_t max = hello.max_version();
  const uint32_t min = hello.min_version() ? hello.min_version() : max;
  const uint32_t chosen = std::min(max, kProtocolVersion);
  if (max == 0 || min > max || chosen < std::max(min, kMinProtocolVersion)) {
    throw ProtocolError(v1::ERROR_UNSUPPORTED_VERSION,
                        "client speaks protocol versions " + std::to_string(min) + ".." + std::to_string(max) +
                            ", this server " + std::to_string(kMinProtocolVersion) + ".." +
                            std::to_string(kProtocolVersion),
                        true);
  }
  if (!ctx_.options.token.empty()) {
    if (!constant_time_equal(hello.token(), ctx_.options.token)) {
      if (ctx_.hello_throttle) ctx_.hello_throttle->failed(address_, Clock::now());
      throw ProtocolError(v1::ERROR_UNAUTHORISED, "missing or wrong token", true);
    }
    if (ctx_.hello_throttle) ctx_.hello_throttle->succeeded(address_);
  }
  hello_done_ = true;
  version_ = chosen;
  chunk_bytes_ = chosen >= kFirstChunkedVersion ? ctx_.options.chunk_bytes : 0;
  viewport_ = static_cast<int>(std::min<uint32_t>(std::max(hello.viewport_width(), hello.viewport_height()), 1u << 20));
  frame_deadline_ = Clock::time_point::max();
  first_view_deadline_ = Clock::now() + seconds(ctx_.options.first_view_timeout_s);
  watchdog_timer_.cancel();

  v1::ServerMessage reply;
  auto* h = reply.mutable_hello();
  h->set_version(chosen);
  h->set_server_name(ctx_.options.server_name);
  h->set_max_frame_bytes(ctx_.options.queue_cap_bytes);
  h->set_max_client_frame_bytes(kMaxClientFrameBytes);
  h->set_max_image_size(static_cast<uint32_t>(ctx_.options.max_image_size));
  h->set_max_levels(static_cast<uint32_t>(ctx_.options.max_levels));
  h->set_max_requests_per_second(ctx_.options.max_requests_per_second);
  enqueue(reply, 0);
}

void Session::on_list() {
  v1::ServerMessage reply;
  auto* list = reply.mutable_dataset_list();
  for (const auto& d : ctx_.datasets->datasets()) {
    auto* s = list->add_datasets();
    s->set_name(d->name);
    for (int n : d->dims) s->add_dims(static_cast<uint32_t>(n));
  }
  enqueue(reply, 0);
}

void Session::on_open(const v1::OpenDataset& open) {
  check_dataset_name(open.name());
  const Dataset* d = ctx_.datasets->find(open.name());
  if (!d) throw ProtocolError(v1::ERROR_UNKNOWN_DATASET, "no dataset named '" + open.name() + "'", false);
  dataset_ = d;
  v1::ServerMessage reply;
  auto* info = reply.mutable_dataset_info();
  info->set_name(d->name);
  for (int n : d->dims) info->add_dims(static_cast<uint32_t>(n));
  for (double s : d->spacing) info->add_spacing(s);
  info->set_value_min(d->value_min);
  info->set_value_max(d->value_max);
  for (int p : d->spectrum.padded_dims()) info->add_padded_dims(static_cast<uint32_t>(p));
  info->set_storage(storage_name(d->spectrum.options().storage));
  for (const auto& k : d->kernels) info->add_kernels(k);
  for (const auto& w : wavelet_names()) info->add_wavelets(w);
  info->set_max_levels(static_cast<uint32_t>(ctx_.options.max_levels));
  info->set_max_image_size(static_cast<uint32_t>(ctx_.options.max_image_size));
  info->set_default_image_size(static_cast<uint32_t>(default_image_size(d->dims, 1)));
  info->set_default_pixel_size(d->default_pixel(default_image_size(d->dims, 1)));
  info->set_predicted_error(d->method.predicted_error);
  info->set_tolerance(d->tolerance);
  enqueue(reply, 0);
}

void Session::on_view(const v1::ViewRequest& request) {
  first_view_deadline_ = Clock::time_point::max();  // any view request, even a refused one, uses the slot
  const uint64_t id = request.request_id();
  if (!dataset_) throw ProtocolError(v1::ERROR_BAD_REQUEST, "no dataset is open", false, id);
  if (id <= last_request_id_) {
    throw ProtocolError(v1::ERROR_BAD_REQUEST,
                        "request id " + std::to_string(id) + " is not above the last one (" +
                            std::to_string(last_request_id_) + ")",
                        false, id);
  }
  const auto now = Clock::now();
  const auto& o = ctx_.options;
  request_tokens_ = std::min(o.request_burst, request_tokens_ + std::chrono::duration<double>(now - request_tokens_at_).count() *
                                                                    o.max_requests_per_second);
  request_tokens_at_ = now;
  if (request_tokens_ < 1) {
    throw ProtocolError(v1::ERROR_RATE_LIMITED,
                        "more than " + std::to_string(o.max_requests_per_second) + " view requests per second",
                        false, id);
  }
  request_tokens_ -= 1;

  int viewport = viewport_;
  if (request.viewport_width() || request.viewport_height()) {
    viewport = static_cast<int>(std::min<uint32_t>(std::max(request.viewport_width(), request.viewport_height()), 1u << 20));
  }
  check_rate_fields(request);
  if (!v1::Coding_IsValid(request.coding())) {
    throw ProtocolError(v1::ERROR_BAD_REQUEST, "unknown coding " + std::to_string(request.coding()), false, id);
  }
  const bool coded = request.coding() == v1::CODING_EMBEDDED ||
                     (request.coding() == v1::CODING_DEFAULT && version_ >= kFirstCodedVersion);
  if (coded && version_ < kFirstCodedVersion) {
    throw ProtocolError(v1::ERROR_BAD_REQUEST, "coding EMBEDDED needs protocol version 3", false, id);
  }
  // A coded view's stream covers every band the viewport rule allows, for
  // interacting requests too (they get a small budget instead of fewer
  // bands), so the settled request after a drag continues the same stream.
  v1::ViewRequest planned = request;
  if (coded) planned.set_interacting(false);
  if (planned.wavelet().empty()) planned.set_wavelet(version_ >= kFirstCdf97DefaultVersion ? "cdf97" : "haar");
  // A raw view queues each band in chunks of chunk_bytes_; a coded one
  // queues packets, and its bands are held to one whole-band frame.
  ViewLimits limits;
  limits.max_image_size = o.max_image_size;
  limits.max_levels = o.max_levels;
  limits.max_band_queue_bytes = band_budget_;
  limits.band_chunk_bytes = coded ? 0 : chunk_bytes_;
  ViewPlan plan = plan_view(planned, *dataset_, viewport, limits);
  plan.interacting = request.interacting();

  // Memory budget: the compute buffers of this view, against everything the
  // server holds now (the view it supersedes is still computing, so counts).
  const size_t slice_bytes = size_t(plan.size) * size_t(plan.size / 2 + 1) * 8;
  const size_t compute_bytes = 3 * slice_bytes;
  if (o.memory_budget_bytes) {
    const size_t used = ctx_.memory_used.fetch_add(compute_bytes) + compute_bytes;
    if (used > o.memory_budget_bytes) {
      ctx_.memory_used.fetch_sub(compute_bytes);
      const auto mib = [](size_t b) { return std::to_string((b + (1 << 19)) >> 20); };
      throw ProtocolError(v1::ERROR_RATE_LIMITED,
                          "server memory budget: this view needs " + mib(compute_bytes) + " MiB, " +
                              mib(used - compute_bytes) + " of " + mib(o.memory_budget_bytes) +
                              " MiB are in use; retry later or ask for a smaller size",
                          false, id);
    }
  }
  last_request_id_ = id;
  // after_current (pipelining): an interacting view that has queued all its
  // frames keeps them, bounded by its budget (the client asks only when they
  // take about a round trip to drain). They now count as this request's, so
  // the writer does not count them as stale and a later superseding request
  // drops them with this view's.
  const bool keep_current = request.after_current() && job_ && job_->finished && job_->plan.interacting &&
                            !job_->cancel_answered;
  if (job_ && !job_->finished) {
    job_->cancelled = true;
    log_view(*job_, "superseded");
  }
  if (keep_current) {
    kept_view_id_ = job_->plan.request_id;  // the frame being written, if it is one, is not stale either
    for (Frame& f : queue_)
      if (f.request_id == kept_view_id_) f.request_id = id;
  } else {
    kept_view_id_ = 0;
    purge_view_frames();
  }
  job_ = std::make_shared<ViewJob>();
  if (o.memory_budget_bytes) {
    job_->lease.pool = &ctx_.memory_used;
    job_->lease.bytes = compute_bytes;
  }
  job_->plan = std::move(plan);
  job_->received = now;

  stale_bytes_run_ = 0;
  stale_frames_run_ = 0;
  if (coded) {
    ViewJob& j = *job_;
    j.coded = true;
    j.key = stream_key(j.plan, coder_name(coder_form(version_)));
    j.held_bytes = request.has_cache() && request.cache().stream_key() == j.key ? request.cache().held_bytes() : 0;
    j.byte_budget = request.byte_budget();
    if (j.byte_budget == 0 && request.interacting()) j.byte_budget = interacting_budget(request, o.interacting_budget_bytes);
    j.target_psnr_db = request.target_psnr_db();
    j.compact_header = request.compact_header();
    pump();  // the header follows once the stream exists
    return;
  }
  const v1::ServerMessage header = view_header(*job_);
  enqueue(header, id);
  job_->bytes_sent += frame_size(header.ByteSizeLong());
  pump();
}

v1::ServerMessage Session::view_header(const ViewJob& job) const {
  const ViewPlan& p = job.plan;
  const uint64_t id = p.request_id;
  v1::ServerMessage header;
  auto* h = header.mutable_view_header();
  h->set_request_id(id);
  // A compact coded header (ViewRequest.compact_header) leaves out the
  // dataset, the frame d, u, v, the band list and the coder's name: 384 ->
  // 159 bytes of frame at 128^2, J = 3, 14 ms at 128 kbit/s on every picture of
  // a drag.
  const bool compact = job.coded && job.compact_header;
  if (!compact) {
    h->set_dataset(dataset_->name);
    to_wire(p.basis.d, h->mutable_d());
    to_wire(p.basis.u, h->mutable_u());
    to_wire(p.basis.v, h->mutable_v());
  }
  h->set_size(static_cast<uint32_t>(p.size));
  h->set_pixel_size(p.pixel);
  h->set_levels(static_cast<uint32_t>(p.levels));
  h->set_wavelet(wavelet_name(p.wavelet));
  h->set_kernel(kernel_name(p.kernel));
  h->set_predicted_error(p.predicted_error);
  for (const BandSlot& b : compact ? std::vector<BandSlot>{} : p.bands) {
    auto* r = h->add_bands();
    r->set_level(static_cast<uint32_t>(b.level));
    r->set_kind(to_wire(b.kind));
    r->set_size(static_cast<uint32_t>(b.size));
  }
  h->set_interacting(p.interacting);
  h->set_finest_level(static_cast<uint32_t>(p.finest_level));
  if (!job.coded) {
    h->set_quantisation(v1::QUANTISATION_INT16_LE);
    if (version_ >= kFirstCodedVersion) h->set_coding(v1::CODING_RAW);
    return header;
  }
  const CodedStream& s = *job.stream;
  h->set_coding(v1::CODING_EMBEDDED);
  h->set_stream_key(job.key);
  if (!compact) h->set_coder(s.coder);
  h->set_resume_offset(job.range.resume_offset);
  if (job.open_header) {
    h->set_stream_open(true);  // length, packets and stop offset follow in the ViewDone
  } else {
    h->set_stream_bytes(s.bytes.size());
    h->set_stream_packets(static_cast<uint32_t>(s.packets.size()));
    h->set_stop_offset(job.range.stop_offset);
  }
  h->set_byte_budget(job.byte_budget);
  h->set_target_psnr_db(job.target_psnr_db);
  h->set_layout(s.layout);
  return header;
}

void Session::on_cancel(const v1::Cancel& cancel) {
  const uint64_t id = cancel.request_id();
  // A view is cancellable until its last frame has gone to the socket, and
  // only once: a cancelled or fully written view is no longer current.
  const bool frames_left = job_ && std::any_of(queue_.begin(), queue_.end(),
                                                [id](const Frame& f) { return f.request_id == id; });
  if (!job_ || job_->plan.request_id != id || job_->cancel_answered || (job_->finished && !frames_left)) {
    throw ProtocolError(v1::ERROR_UNKNOWN_REQUEST,
                        "request " + std::to_string(id) + " is not the session's current view", false, id);
  }
  job_->cancelled = true;
  job_->cancel_answered = true;
  purge_view_frames();
  finish_view(*job_, true);
}

// ------------------------------------------------------------------ producing

void Session::pump() {
  if (closed_ || closing_ || !job_ || job_->finished) return;
  if (producing_) {
    // The task in flight may be the current view's streamed encode: its
    // packets so far are queued meanwhile (a superseding view waits).
    if (job_->streaming) queue_packets(*job_);
    return;
  }
  auto job = job_;
  auto self = shared_from_this();
  if (job->coded) {
    pump_coded(job);
    return;
  }
  const auto& hook = ctx_.options.pool_hook;
  if (!job->computed) {
    producing_ = true;
    const int threads = ctx_.options.job_threads;
    // Pool tasks catch everything: an exception escaping asio::thread_pool's
    // run() would terminate the process.
    asio::post(*ctx_.pool, [self, job, threads, hook] {
      try {
        if (!job->cancelled) {
          if (hook) hook("compute", job->plan.request_id);
          job->result = compute_view(job->plan, threads);
        }
      } catch (const std::exception& e) {
        job->error = e.what();
      } catch (...) {
        job->error = "unknown exception";
      }
      asio::post(self->strand_, self->guarded([self, job] {
        self->producing_ = false;
        self->wake_.cancel();  // the writer re-checks: a half-closed session may be done
        self->on_computed(job);
        self->pump();
      }));
    });
    return;
  }
  if (job->next_band < job->plan.bands.size()) {
    const size_t index = job->next_band;
    const BandSlot slot = job->plan.bands[index];
    // Resumed by the writer once enough queued bytes have been written.
    // All chunks of a band are queued together, so the bound covers them all.
    if (queued_bytes_ + band_queue_bytes_bound(slot.size, chunk_bytes_) > band_budget_) return;
    producing_ = true;
    const size_t max_frame = ctx_.options.queue_cap_bytes;
    const size_t chunk_bytes = chunk_bytes_;
    const bool chunked = version_ >= kFirstChunkedVersion;
    asio::post(*ctx_.pool, [self, job, index, slot, max_frame, chunk_bytes, chunked, hook] {
      std::vector<std::string> frames;
      double ms = 0;
      try {
        if (!job->cancelled) {
          if (hook) hook("band", job->plan.request_id);
          const auto t0 = Clock::now();
          const QuantisedBand q = quantise_band(band_of(job->result->bands, slot), slot.level, slot.kind);
          v1::ServerMessage m;
          if (chunked) {
            for (v1::Band& chunk : band_to_chunks(q, job->plan.request_id, static_cast<uint32_t>(index), chunk_bytes)) {
              *m.mutable_band() = std::move(chunk);
              frames.push_back(encode_frame(m, max_frame));
            }
          } else {
            band_to_message(q, job->plan.request_id, static_cast<uint32_t>(index), *m.mutable_band());
            frames.push_back(encode_frame(m, max_frame));
          }
          ms = ms_between(t0, Clock::now());
        }
      } catch (const std::exception& e) {
        frames.clear();
        job->error = e.what();
      } catch (...) {
        frames.clear();
        job->error = "unknown exception";
      }
      asio::post(self->strand_, self->guarded([self, job, frames = std::move(frames), ms]() mutable {
        self->producing_ = false;
        self->wake_.cancel();  // the writer re-checks: a half-closed session may be done
        self->on_band_encoded(job, std::move(frames), ms);
        self->pump();
      }));
    });
    return;
  }
  finish_view(*job, false);
}

void Session::pump_coded(const std::shared_ptr<ViewJob>& job) {
  if (!job->stream) {
    // A kept prefix serves a request whose budget it covers; a request
    // without a budget (or with a target) needs the whole stream.
    const bool budgeted = job->byte_budget > 0 && job->target_psnr_db <= 0;
    const uint64_t prefix = budgeted ? prefix_bytes_for(job->held_bytes, job->byte_budget) : 0;
    if (last_stream_ && last_stream_->key == job->key &&
        (last_stream_->complete || (budgeted && prefix <= last_stream_->code_bytes))) {
      start_stream(*job, last_stream_);
      job->quantise_ms = 0;  // nothing encoded for this request
      if (closing_ || closed_) return;
    } else {
      producing_ = true;
      auto self = shared_from_this();
      const int threads = ctx_.options.job_threads;
      const auto& hook = ctx_.options.pool_hook;
      // Version 5 streams a whole-stream request (no budget, no target) as
      // it is coded; budgeted and target requests, and older clients, get
      // the header once the stream (or prefix) is coded.
      const bool streamed = version_ >= kFirstStreamedVersion && job->byte_budget == 0 && job->target_psnr_db <= 0;
      // Catches everything, as the raw path's pool tasks do.
      asio::post(*ctx_.pool, [self, job, threads, hook, prefix, streamed, form = coder_form(version_)] {
        std::shared_ptr<const CodedStream> stream;
        try {
          if (!job->cancelled) {
            if (hook) hook("compute", job->plan.request_id);
            job->result = compute_view(job->plan, threads);
            CodedBatchSink sink;
            if (streamed) {
              sink = [&](CodedBatch batch) {
                if (job->cancelled) return false;
                if (hook) hook("coded_batch", job->plan.request_id);
                asio::post(self->strand_, self->guarded([self, job, batch = std::move(batch)]() mutable {
                  self->on_coded_batch(job, std::move(batch));
                }));
                return !job->cancelled.load();
              };
            }
            stream = encode_coded_view(job->plan, *job->result, form, prefix, sink);
            job->result->bands = WaveletBands{};  // the stream is all the session keeps
          }
        } catch (const std::exception& e) {
          job->error = e.what();
        } catch (...) {
          job->error = "unknown exception";
        }
        asio::post(self->strand_, self->guarded([self, job, stream = std::move(stream)]() mutable {
          self->producing_ = false;
          self->wake_.cancel();  // the writer re-checks: a half-closed session may be done
          self->on_coded_computed(job, std::move(stream));
          self->pump();  // the current view may be a newer one, waiting for this task to end
        }));
      });
      return;
    }
  }
  if (!queue_packets(*job) || job->streaming || !job->header_sent) return;
  finish_view(*job, false);
}

bool Session::queue_packets(ViewJob& job) {
  if (!job.header_sent) return false;
  // Packets are small (the coder's <= ~600 bytes), so they are queued one by
  // one while they fit under the cap; the writer calls pump() again.
  const CodedStream& s = *job.stream;
  const size_t cap = ctx_.options.queue_cap_bytes;
  v1::ServerMessage m;
  while (job.next_packet < job.range.end) {
    const PacketInfo& info = s.packets[job.next_packet];
    if (queued_bytes_ + info.size + 64 > band_budget_) return false;
    auto* p = m.mutable_packet();
    p->set_request_id(job.plan.request_id);
    p->set_index(static_cast<uint32_t>(job.next_packet));
    p->set_offset(info.offset);
    p->set_payload(s.bytes.data() + info.offset, info.size);
    p->set_steps(info.steps);
    p->set_psnr_db(info.psnr_db);
    std::string frame = encode_frame(m, cap);
    job.bytes_sent += frame.size();
    push_frame(std::move(frame), job.plan.request_id);
    job.next_packet++;
    job.packets_sent++;
  }
  return true;
}

void Session::on_coded_batch(const std::shared_ptr<ViewJob>& job, CodedBatch batch) {
  if (job != job_ || job->cancelled || job->finished || closed_ || closing_) return;  // stale: dropped
  if (!job->growing) {
    auto g = std::make_shared<CodedStream>();
    g->key = job->key;
    g->coder = coder_name(coder_form(version_));
    g->layout = std::move(batch.layout);
    g->complete = false;
    job->growing = g;
    job->stream = g;
    job->streaming = true;
    job->computed = true;
  }
  CodedStream& g = *job->growing;
  if (batch.offset != g.bytes.size()) {  // a broken invariant of the coder's batches
    fail(v1::ERROR_INTERNAL, "streamed view: batch at byte " + std::to_string(batch.offset) + " after " +
                                 std::to_string(g.bytes.size()));
    return;
  }
  g.bytes += batch.bytes;
  g.packets.insert(g.packets.end(), batch.packets.begin(), batch.packets.end());
  if (!job->header_sent) {
    // The first packet the client does not hold whole (select_packets of
    // the packets so far); until it exists, nothing is sent.
    const PacketRange r = select_packets(g.packets, job->held_bytes, 0, 0);
    if (r.first == g.packets.size()) return;
    job->range = r;
    job->next_packet = r.first;
    job->open_header = true;
    const v1::ServerMessage header = view_header(*job);
    if (!enqueue(header, job->plan.request_id)) return;
    job->bytes_sent += frame_size(header.ByteSizeLong());
    job->header_sent = true;
  }
  job->range.end = g.packets.size();
  queue_packets(*job);
}

// As on_computed, for the coded stream. The handler calls pump() after it
// whatever happened here: when this task was a superseded view's, the
// current view waited for it (producing_) and starts now. Returning without
// that left the newer view unstarted, and a client that had half-closed held
// its session until the idle timeout (found by tests/fuzz session).
void Session::on_coded_computed(const std::shared_ptr<ViewJob>& job, std::shared_ptr<const CodedStream> stream) {
  job->streaming = false;
  job->growing.reset();
  if (!take_computed(job)) return;
  last_stream_ = stream;
  if (job->header_sent) {
    // Streamed: the whole stream, whose first packets (and bytes) are those
    // of the batches; the packets after them are selected now.
    job->stream = std::move(stream);
    job->quantise_ms = job->stream->encode_ms;
    job->range = select_packets(job->stream->packets, job->held_bytes, 0, 0);
    return;
  }
  start_stream(*job, std::move(stream));
}

void Session::start_stream(ViewJob& job, std::shared_ptr<const CodedStream> stream) {
  job.stream = std::move(stream);
  job.computed = true;
  job.quantise_ms = job.stream->encode_ms;
  job.range = select_packets(job.stream->packets, job.held_bytes, job.byte_budget, job.target_psnr_db);
  job.next_packet = job.range.first;
  const v1::ServerMessage header = view_header(job);
  if (enqueue(header, job.plan.request_id)) job.bytes_sent += frame_size(header.ByteSizeLong());
  job.header_sent = true;
}

bool Session::take_computed(const std::shared_ptr<ViewJob>& job) {
  if (job != job_ || job->cancelled || closed_ || closing_) {
    job->result.reset();  // as in on_band_encoded
    job->lease.release();
    return false;
  }
  if (!job->error.empty()) {
    job->finished = true;
    job->lease.release();
    send_error(ProtocolError(v1::ERROR_INTERNAL, "view computation failed: " + job->error, false,
                             job->plan.request_id));
    log_view(*job, "failed");
    return false;
  }
  return true;
}

void Session::on_computed(const std::shared_ptr<ViewJob>& job) {
  if (take_computed(job)) job->computed = true;
}

void Session::on_band_encoded(const std::shared_ptr<ViewJob>& job, std::vector<std::string> frames, double ms) {
  if (job != job_ || job->cancelled || closed_ || closing_) {
    job->result.reset();  // the task has ended: the result is the strand's again (finish_view left it)
    return;
  }
  if (!job->error.empty()) {
    job->finished = true;
    job->result.reset();
    job->lease.release();
    send_error(ProtocolError(v1::ERROR_INTERNAL, "band encoding failed: " + job->error, false,
                             job->plan.request_id));
    return;
  }
  size_t bytes = 0;
  for (const std::string& frame : frames) bytes += frame.size();
  // pump() checked the band against the budget, but control replies may have
  // been queued while it was encoded: the cap holds for the sum.
  if (queued_bytes_ + bytes > ctx_.options.queue_cap_bytes) {
    fail(v1::ERROR_SLOW_CONSUMER, slow_consumer_message());
    return;
  }
  const auto now = Clock::now();
  for (std::string& frame : frames) queue_.push_back(Frame{std::move(frame), job->plan.request_id, now});
  queued_bytes_ += bytes;
  note_queued();
  stat_peak_ = std::max(stat_peak_.load(), queued_bytes_);
  wake_.cancel();
  job->next_band++;
  job->bands_sent++;
  job->bytes_sent += bytes;
  job->quantise_ms += ms;
}

void Session::finish_view(ViewJob& job, bool cancelled) {
  job.finished = true;
  ctx_.views_finished++;
  // A cancel can arrive while this view's pool task runs (computing, or
  // encoding a band from job.result): the task owns job.result until its
  // completion handler, which drops it. Touching it here raced with the
  // task (a double free, found by tests/fuzz session).
  const bool task_owns_result = producing_;
  const double slice_ms = !task_owns_result && job.result ? job.result->slice_ms : 0;
  const double fwd_ms = !task_owns_result && job.result ? job.result->fwd_ms : 0;
  if (!task_owns_result) job.result.reset();
  job.lease.release();
  v1::ServerMessage m;
  auto* done = m.mutable_view_done();
  done->set_request_id(job.plan.request_id);
  done->set_slice_ms(slice_ms);
  done->set_fwd_ms(fwd_ms);
  done->set_quantise_ms(job.quantise_ms);
  done->set_total_ms(ms_between(job.received, Clock::now()));
  done->set_bytes_sent(job.bytes_sent);
  done->set_bands_sent(job.bands_sent);
  done->set_cancelled(cancelled);
  if (job.coded && job.stream) {
    const auto& packets = job.stream->packets;
    const size_t sent_end = job.next_packet;
    done->set_stream_end(sent_end > 0 ? packets[sent_end - 1].offset + packets[sent_end - 1].size : 0);
    done->set_packets_sent(job.packets_sent);
    done->set_stop(cancelled ? v1::STOP_UNSPECIFIED : job.range.stop);
    done->set_psnr_db(sent_end > 0 ? packets[sent_end - 1].psnr_db : 0.f);
    if (job.open_header && !cancelled) {
      done->set_stream_bytes(job.stream->bytes.size());
      done->set_stream_packets(static_cast<uint32_t>(packets.size()));
    }
  }
  enqueue(m, job.plan.request_id);
  if (!cancelled) stat_views_++;
  if (ctx_.session_log->should_log(LogLevel::info)) {
    char line[512];
    std::snprintf(line, sizeof line,
                  "view session=%" PRIu64 " request=%" PRIu64
                  " dataset=%s dir=(%.3f,%.3f,%.3f) M=%d s=%.4g J=%d finest=%d wavelet=%s kernel=%s%s"
                  " bands=%u bytes=%" PRIu64 " slice=%.1fms fwd=%.1fms quantise=%.1fms total=%.1fms%s",
                  id_, job.plan.request_id, job.plan.dataset->name.c_str(), job.plan.basis.d.x,
                  job.plan.basis.d.y, job.plan.basis.d.z, job.plan.size, job.plan.pixel, job.plan.levels,
                  job.plan.finest_level, wavelet_name(job.plan.wavelet).c_str(),
                  kernel_name(job.plan.kernel).c_str(), job.plan.interacting ? " interacting" : "",
                  job.bands_sent, job.bytes_sent, slice_ms, fwd_ms, job.quantise_ms, done->total_ms(),
                  cancelled ? " cancelled" : "");
    ctx_.session_log->info("{}", line);
  }
}

void Session::log_view(const ViewJob& job, const char* outcome) {
  ctx_.session_log->info("view session={} request={} dataset={} bands={} bytes={} {}", id_, job.plan.request_id,
                         job.plan.dataset->name, job.bands_sent, job.bytes_sent, outcome);
}

// ------------------------------------------------------------------ queue and writing

std::string Session::slow_consumer_message() const {
  return "send queue full (" + std::to_string(queued_bytes_) + " of " + std::to_string(ctx_.options.queue_cap_bytes) +
         " bytes): the client does not read";
}

bool Session::enqueue(const v1::ServerMessage& message, uint64_t request_id) {
  if (closing_ || closed_) return false;
  std::string frame;
  try {
    frame = encode_frame(message, ctx_.options.queue_cap_bytes);
  } catch (const ProtocolError& e) {
    fail(v1::ERROR_INTERNAL, std::string("reply not sent: ") + e.what());
    return false;
  }
  if (queued_bytes_ + frame.size() > ctx_.options.queue_cap_bytes) {
    fail(v1::ERROR_SLOW_CONSUMER, slow_consumer_message());
    return false;
  }
  push_frame(std::move(frame), request_id);
  return true;
}

void Session::push_frame(std::string frame, uint64_t request_id) {
  queued_bytes_ += frame.size();
  queue_.push_back(Frame{std::move(frame), request_id, Clock::now()});
  note_queued();
  stat_peak_ = std::max(stat_peak_.load(), queued_bytes_);
  wake_.cancel();
}

void Session::note_queued() {
  const size_t now = queued_bytes_;
  // Modular arithmetic: a decrease adds the two's complement.
  ctx_.memory_used.fetch_add(now - queued_reported_);
  queued_reported_ = now;
  stat_queued_ = now;
}

void Session::purge_view_frames() {
  auto keep = queue_.begin();
  for (auto it = queue_.begin(); it != queue_.end(); ++it) {
    if (it->request_id != 0) {
      queued_bytes_ -= it->bytes.size();
    } else {
      if (keep != it) *keep = std::move(*it);
      ++keep;
    }
  }
  queue_.erase(keep, queue_.end());
  note_queued();
}

v1::ServerMessage Session::error_message(const ProtocolError& error) {
  v1::ServerMessage m;
  auto* e = m.mutable_error();
  e->set_code(error.code());
  e->set_message(error.what());
  e->set_request_id(error.request_id());
  e->set_fatal(error.fatal());
  // The client's own mistakes are warnings; our failures are errors.
  log_problem(error.code() == v1::ERROR_INTERNAL ? LogLevel::err : LogLevel::warn,
              "error " + v1::ErrorCode_Name(error.code()) + " (request " + std::to_string(error.request_id()) +
                  "): " + error.what());
  return m;
}

void Session::send_error(const ProtocolError& error) { enqueue(error_message(error), 0); }

void Session::fail(v1::ErrorCode code, const std::string& message, uint64_t request_id) {
  if (closing_ || closed_) return;
  if (!transport_ready_) {
    // TLS handshake not completed: nothing can be sent.
    log_problem(LogLevel::warn, "closed before the TLS handshake completed: " + message);
    close();
    return;
  }
  closing_ = true;
  if (job_) job_->cancelled = true;
  // The goodbye replaces everything not yet being written, so it may pass the
  // cap by at most its own size (the message is the server's, ~100 bytes;
  // encode_frame's limit is only a backstop). If even that fails, close hard.
  for (const Frame& f : queue_) queued_bytes_ -= f.bytes.size();
  queue_.clear();
  try {
    push_frame(encode_frame(error_message(ProtocolError(code, message, true, request_id)), ctx_.options.queue_cap_bytes),
               0);
  } catch (const std::exception&) {
    close();
    return;
  }
  goodbye_deadline_ = Clock::now() + std::chrono::seconds(2);
  watchdog_timer_.cancel();
}

void Session::on_handler_exception(std::exception_ptr e, const char* where) {
  std::string what = "unknown exception";
  try {
    std::rethrow_exception(e);
  } catch (const std::exception& x) {
    what = x.what();
  } catch (...) {
  }
  log_problem(LogLevel::err, std::string(where) + " failed: " + what);
  try {
    fail(v1::ERROR_INTERNAL, std::string("internal error in ") + where);
  } catch (...) {
    close();
  }
}

void Session::log_problem(LogLevel level, const std::string& text) {
  if (!ctx_.session_log->should_log(level)) return;  // a filtered line does not count against the limit
  std::uint64_t suppressed = 0;
  if (!log_limit_.admit(Clock::now(), suppressed)) return;
  log_suppressed(suppressed);
  ctx_.session_log->log(level, "session {} {}: {}", id_, peer_, text);
}

void Session::log_suppressed(std::uint64_t count) {
  if (count == 0) return;
  ctx_.session_log->warn("session {} {}: suppressed {} warning/error lines (at most {} per {} s)", id_, peer_, count,
                         ctx_.options.session_log_lines, ctx_.options.session_log_interval_s);
}

void Session::close() {
  if (closed_) return;
  closed_ = true;
  log_suppressed(log_limit_.take_suppressed());
  closing_ = true;
  if (job_) job_->cancelled = true;
  boost::system::error_code ec;
  transport_.socket().shutdown(tcp::socket::shutdown_both, ec);
  transport_.socket().close(ec);
  wake_.cancel();
  hello_timer_.cancel();
  shape_timer_.cancel();
  uplink_timer_.cancel();
  watchdog_timer_.cancel();
  inbox_.clear();
  queue_.clear();
  queued_bytes_ = 0;
  note_queued();
  // The SSL stream itself goes with the session, once its coroutines have
  // seen the close (a moment later); given back here since every session
  // passes here, while the context may be gone by the time the last
  // handler holding the session is destroyed (a server stopped with no grace).
  ctx_.memory_used.fetch_sub(tls_charge_);
  tls_charge_ = 0;
  stat_open_ = false;
}

asio::awaitable<void> Session::write_shaped(const std::string& bytes, Clock::time_point queued) {
  if (!shaper_) {
    co_await asio::async_write(transport_, asio::buffer(bytes), asio::use_awaitable);
    stat_written_ += bytes.size();
    last_activity_ = Clock::now();
    co_return;
  }
  size_t pos = 0;
  while (pos < bytes.size()) {
    const size_t n = std::min(shaper_->chunk_bytes(), bytes.size() - pos);
    const auto when = shaper_->schedule(n, queued);
    if (when > Clock::now()) {
      shape_timer_.expires_at(when);
      co_await shape_timer_.async_wait(asio::use_awaitable);
    }
    co_await asio::async_write(transport_, asio::buffer(bytes.data() + pos, n), asio::use_awaitable);
    pos += n;
    stat_written_ += n;
    last_activity_ = Clock::now();
  }
}

asio::awaitable<void> Session::writer(std::shared_ptr<Session> self) {
  (void)self;
  try {
    while (!transport_ready_ && !closed_) {  // TLS: the reader's handshake first
      wake_.expires_at(Clock::time_point::max());
      boost::system::error_code ec;
      co_await wake_.async_wait(asio::redirect_error(asio::use_awaitable, ec));
    }
    while (!closed_) {
      if (queue_.empty()) {
        if (closing_) {
          // Goodbye written: half-close; the reader drains until the peer closes.
          // TLS: a TCP half-close without close_notify (common/tls.h).
          boost::system::error_code ec;
          transport_.socket().shutdown(tcp::socket::shutdown_send, ec);
          break;
        }
        if (read_closed_ && !producing_ && (!job_ || job_->finished) && inbox_.empty()) {
          close();  // half-closed by the client and everything it asked for is written
          break;
        }
        wake_.expires_at(Clock::time_point::max());
        boost::system::error_code ec;
        co_await wake_.async_wait(asio::redirect_error(asio::use_awaitable, ec));
        continue;
      }
      Frame frame = std::move(queue_.front());
      queue_.pop_front();
      co_await write_shaped(frame.bytes, frame.queued);
      if (closed_) break;
      if (frame.request_id != 0 && frame.request_id < last_request_id_ && frame.request_id != kept_view_id_) {
        // A frame of a view already superseded when it was written.
        stale_bytes_run_ += frame.bytes.size();
        stale_frames_run_++;
        stat_stale_bytes_ = std::max<uint64_t>(stat_stale_bytes_.load(), stale_bytes_run_);
        stat_stale_frames_ = std::max<uint64_t>(stat_stale_frames_.load(), stale_frames_run_);
      }
      queued_bytes_ -= frame.bytes.size();
      note_queued();
      pump();
    }
  } catch (const std::exception&) {
    close();
  }
}

asio::awaitable<void> Session::watchdog(std::shared_ptr<Session> self) {
  (void)self;
  const auto idle = seconds(ctx_.options.idle_timeout_s);
  while (!closed_) {
    const auto now = Clock::now();
    if (closing_) {
      if (now >= goodbye_deadline_) {
        close();
        break;
      }
    } else if (now >= frame_deadline_) {
      fail(v1::ERROR_TIMEOUT, hello_done_ ? "frame not completed within the read timeout"
                                          : "no hello within the hello timeout");
      continue;
    } else if (now >= first_view_deadline_) {
      fail(v1::ERROR_TIMEOUT, "no view request within the first-view timeout after hello");
      continue;
    } else if (now >= last_activity_ + idle) {
      fail(v1::ERROR_TIMEOUT, "idle timeout");
      continue;
    }
    const auto deadline =
        closing_ ? goodbye_deadline_ : std::min({frame_deadline_, first_view_deadline_, last_activity_ + idle});
    watchdog_timer_.expires_at(deadline);
    boost::system::error_code ec;
    co_await watchdog_timer_.async_wait(asio::redirect_error(asio::use_awaitable, ec));
  }
}

}  // namespace fwvr
