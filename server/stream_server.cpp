#include "server/stream_server.h"

#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/thread_pool.hpp>

#include <malloc.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <future>

#include "common/error.h"
#include "common/wire.h"
#include "server/session.h"

namespace fwvr {

struct StreamServer::Impl {
  // First, so destroyed last: sessions hold a reference to the context (its
  // memory count, loggers, TLS context, the throttle), and the io_context
  // and the pool destroy the handlers and tasks that still own sessions and
  // their views' memory leases when they go; with the context declared after
  // them, those releases wrote into a destroyed context.
  std::unique_ptr<HelloThrottle> hello_throttle;
  SessionContext context;
  asio::io_context io;
  std::optional<asio::executor_work_guard<asio::io_context::executor_type>> guard;
  std::unique_ptr<asio::thread_pool> pool;
  std::optional<tcp::acceptor> acceptor;
  std::vector<std::thread> threads;
  mutable std::mutex mutex;
  std::vector<std::weak_ptr<Session>> sessions;
  asio::ip::address bound;
  uint64_t next_id = 1;
  bool listening = false;
  bool started = false;
  bool stopped = false;

  // Accept errors: out of descriptors (EMFILE, ENFILE) or kernel memory,
  // retrying at once would spin at 100 % of a core while nothing frees one,
  // so the acceptor waits kAcceptBackoff (as the Asio examples do) and the
  // error is logged at most once per kAcceptLogInterval, with the count.
  static constexpr auto kAcceptBackoff = std::chrono::milliseconds(100);
  static constexpr auto kAcceptLogInterval = std::chrono::seconds(5);
  std::optional<asio::steady_timer> accept_timer;
  // malloc_trim(0) every trim_interval_s while views finish: glibc keeps the
  // freed slices, bands and queues of a burst in its arenas otherwise
  // (issue #11: RSS 100-315 MB after a soak against 34 MB at start).
  std::optional<asio::steady_timer> trim_timer;
  uint64_t trimmed_at_views = 0;
  void trim_next();
  std::chrono::steady_clock::time_point accept_logged_at{};
  uint64_t accept_errors_unlogged = 0;

  void accept_next();
  void on_accept_error(const boost::system::error_code& ec);
  // Sessions holding a slot: open and not refused; `address` non-empty:
  // from that client address only.
  size_t live_sessions_locked(const std::string& address = {}, bool include_refused = false) const {
    size_t n = 0;
    for (const auto& w : sessions) {
      auto s = w.lock();
      if (!s) continue;
      const SessionStats st = s->stats();
      if (st.open && (include_refused || !st.refused) && (address.empty() || st.address == address)) ++n;
    }
    return n;
  }
};

StreamServer::StreamServer(std::shared_ptr<const DatasetRegistry> datasets, StreamServerOptions options)
    : impl_(std::make_unique<Impl>()) {
  require(datasets != nullptr, "stream server: no dataset registry");
  require(options.io_threads >= 1 && options.io_threads <= 64, "--io-threads must be in [1, 64]");
  require(options.workers >= 0 && options.workers <= 256, "--workers must be in [0, 256]");
  require(options.job_threads >= 0 && options.job_threads <= 256, "--job-threads must be in [0, 256]");
  require(options.max_sessions >= 1, "--max-sessions must be >= 1");
  require(options.trim_interval_s >= 0, "--trim-interval must be >= 0");
  require(options.max_sessions_per_address >= 0, "--max-sessions-per-address must be >= 0 (0: no limit)");
  require(options.max_image_size >= 2 && options.max_image_size <= 8192, "--max-image-size must be in [2, 8192]");
  require(options.max_levels >= 0 && options.max_levels <= 16, "--max-levels must be in [0, 16]");
  require(options.queue_cap_bytes >= 2 * options.control_reserve_bytes && options.queue_cap_bytes <= (size_t{1} << 31),
          "--queue-cap must be at least twice the control reserve and at most 2 GiB");
  require(options.chunk_bytes == 0 || (options.chunk_bytes >= 256 && options.chunk_bytes <= options.queue_cap_bytes),
          "--chunk-bytes must be 0 (whole bands) or in [256, queue cap]");
  require(options.max_requests_per_second > 0 && options.request_burst >= 1, "request rate limits must be positive");
  require(options.hello_timeout_s > 0 && options.idle_timeout_s > 0 && options.read_timeout_s > 0 &&
              options.first_view_timeout_s > 0,
          "timeouts must be positive");
  require(options.session_log_lines >= 1 && options.session_log_interval_s > 0,
          "the session log limit needs at least one line per positive interval");
  check_link_shape(options.link);
  require(options.tls_cert_file.empty() == options.tls_key_file.empty(),
          "TLS needs both --tls-cert and --tls-key (one was given without the other)");
  const bool tls = !options.tls_cert_file.empty();
  require(options.token.empty() || tls || options.allow_plaintext_token,
          "--token without TLS would send the token in clear text: give --tls-cert and --tls-key, or "
          "--allow-plaintext-token on a trusted network");
  if (tls) impl_->context.tls = make_server_tls_context(options.tls_cert_file, options.tls_key_file);
  impl_->hello_throttle = std::make_unique<HelloThrottle>(options.hello_throttle);
  impl_->context.hello_throttle = impl_->hello_throttle.get();
  impl_->context.datasets = std::move(datasets);
  impl_->context.server_log = make_logger("server", options.log_level, options.log_sink);
  impl_->context.session_log = make_logger("session", options.log_level, options.log_sink);
  impl_->context.options = std::move(options);
}

StreamServer::~StreamServer() { stop(0); }

void StreamServer::Impl::on_accept_error(const boost::system::error_code& ec) {
  const auto now = std::chrono::steady_clock::now();
  ++accept_errors_unlogged;
  if (now - accept_logged_at >= kAcceptLogInterval) {
    context.server_log->error("accept failed: {}{}; retrying every {} ms", ec.message(),
                              accept_errors_unlogged > 1
                                  ? " (" + std::to_string(accept_errors_unlogged) + " times since the last report)"
                                  : std::string(),
                              kAcceptBackoff.count());
    accept_logged_at = now;
    accept_errors_unlogged = 0;
  }
  const bool resources = ec == asio::error::no_descriptors || ec.value() == ENFILE || ec.value() == ENOBUFS ||
                         ec.value() == ENOMEM;
  if (!resources) {
    accept_next();  // e.g. ECONNABORTED: that connection is gone, the next may be fine
    return;
  }
  accept_timer->expires_after(kAcceptBackoff);
  accept_timer->async_wait([this](boost::system::error_code wait_ec) {
    if (wait_ec || !acceptor->is_open()) return;
    accept_next();
  });
}

void StreamServer::Impl::trim_next() {
  const double s = context.options.trim_interval_s;
  if (s <= 0) return;
  trim_timer->expires_after(std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(s)));
  trim_timer->async_wait([this](boost::system::error_code ec) {
    if (ec || context.stopping) return;
    const uint64_t views = context.views_finished.load();
    if (views != trimmed_at_views) {
      trimmed_at_views = views;
      ::malloc_trim(0);
    }
    trim_next();
  });
}

void StreamServer::Impl::accept_next() {
  acceptor->async_accept([this](boost::system::error_code ec, tcp::socket socket) {
    if (ec == asio::error::operation_aborted || !acceptor->is_open()) return;
    if (ec) {
      on_accept_error(ec);
      return;
    }
    auto strand = asio::make_strand(io);
    std::shared_ptr<Session> session;
    std::string busy;
    {
      std::lock_guard lock(mutex);
      std::erase_if(sessions, [](const std::weak_ptr<Session>& w) { return w.expired(); });
      session = std::make_shared<Session>(std::move(socket), strand, context, next_id++);
      const std::string address = session->stats().address;
      if (live_sessions_locked() >= static_cast<size_t>(context.options.max_sessions)) {
        busy = "server busy: " + std::to_string(context.options.max_sessions) + " sessions";
      } else if (context.options.max_sessions_per_address > 0 &&
                 live_sessions_locked(address) >= static_cast<size_t>(context.options.max_sessions_per_address)) {
        busy = "server busy: " + std::to_string(context.options.max_sessions_per_address) +
               " sessions from this address";
      }
      sessions.push_back(session);
    }
    if (!busy.empty()) {
      session->start(v1::ERROR_SERVER_BUSY, busy);
    } else {
      session->start();
    }
    accept_next();
  });
}

void StreamServer::listen() {
  Impl& m = *impl_;
  require(!m.listening, "stream server: listen() twice");
  const auto& o = m.context.options;
  boost::system::error_code ec;
  // An IP address as it is, else a host name resolved (first address;
  // "localhost" gives 127.0.0.1 or ::1 as /etc/hosts says).
  tcp::endpoint endpoint;
  const auto address = asio::ip::make_address(o.bind, ec);
  if (!ec) {
    endpoint = tcp::endpoint(address, o.port);
  } else {
    tcp::resolver resolver(m.io);
    const auto results = resolver.resolve(o.bind, std::to_string(o.port), tcp::resolver::passive, ec);
    require(!ec && !results.empty(), "--bind: '" + o.bind + "' is neither an IP address nor a host name that resolves" +
                                         (ec ? ": " + ec.message() : std::string()));
    endpoint = results.begin()->endpoint();
  }
  m.acceptor.emplace(m.io);
  m.accept_timer.emplace(m.io);
  m.trim_timer.emplace(m.io);
  m.acceptor->open(endpoint.protocol(), ec);
  if (!ec) m.acceptor->set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) m.acceptor->bind(endpoint, ec);
  if (!ec) m.acceptor->listen(asio::socket_base::max_listen_connections, ec);
  require(!ec, "cannot listen on " + o.bind + ":" + std::to_string(o.port) + ": " + ec.message());
  port_ = m.acceptor->local_endpoint().port();
  m.bound = m.acceptor->local_endpoint().address();
  m.listening = true;
}

void StreamServer::start() {
  Impl& m = *impl_;
  require(!m.started, "stream server started twice");
  if (!m.listening) listen();
  const auto& o = m.context.options;
  const int workers = o.workers > 0 ? o.workers : std::max(1u, std::thread::hardware_concurrency());
  m.pool = std::make_unique<asio::thread_pool>(workers);
  m.context.pool = m.pool.get();
  m.guard.emplace(m.io.get_executor());
  m.started = true;
  m.accept_next();
  m.trim_next();
  for (int i = 0; i < o.io_threads; ++i) m.threads.emplace_back([&m] { m.io.run(); });
}

void StreamServer::stop(int grace_ms) {
  Impl& m = *impl_;
  if (!m.started || m.stopped) return;
  m.stopped = true;
  m.context.stopping = true;
  {
    std::promise<void> closed;
    asio::post(m.io, [&m, &closed] {
      boost::system::error_code ec;
      m.acceptor->close(ec);
      m.accept_timer->cancel();
      m.trim_timer->cancel();
      closed.set_value();
    });
    closed.get_future().wait();
  }
  std::vector<std::shared_ptr<Session>> live;
  {
    std::lock_guard lock(m.mutex);
    for (auto& w : m.sessions) {
      if (auto s = w.lock()) live.push_back(std::move(s));
    }
  }
  for (auto& s : live) s->shutdown(v1::ERROR_SHUTTING_DOWN, "server shutting down");
  live.clear();
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(grace_ms);
  while (session_count() > 0 && std::chrono::steady_clock::now() < until) {  // refused ones included
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  // Compute tasks finish (they are bounded); their completions may still post
  // to strands, which the io threads run or, once stopped, destroy.
  m.pool->join();
  m.guard.reset();
  m.io.stop();
  for (auto& t : m.threads) t.join();
  m.threads.clear();
}

std::string StreamServer::address() const {
  const auto& a = impl_->bound;
  return (a.is_v6() ? "[" + a.to_string() + "]" : a.to_string()) + ":" + std::to_string(port_);
}

std::vector<SessionStats> StreamServer::session_stats() const {
  std::lock_guard lock(impl_->mutex);
  std::vector<SessionStats> out;
  for (const auto& w : impl_->sessions) {
    if (auto s = w.lock()) out.push_back(s->stats());
  }
  return out;
}

size_t StreamServer::memory_in_use() const { return impl_->context.memory_used.load(); }

size_t StreamServer::session_count() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->live_sessions_locked({}, true);
}

}  // namespace fwvr
