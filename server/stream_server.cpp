#include "server/stream_server.h"

#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/thread_pool.hpp>

#include <chrono>
#include <cstdio>
#include <future>

#include "common/error.h"
#include "common/wire.h"
#include "server/session.h"

namespace fwvr {

struct StreamServer::Impl {
  asio::io_context io;
  std::optional<asio::executor_work_guard<asio::io_context::executor_type>> guard;
  std::unique_ptr<asio::thread_pool> pool;
  std::optional<tcp::acceptor> acceptor;
  std::vector<std::thread> threads;
  SessionContext context;
  mutable std::mutex mutex;
  std::vector<std::weak_ptr<Session>> sessions;
  asio::ip::address bound;
  uint64_t next_id = 1;
  bool started = false;
  bool stopped = false;

  void accept_next();
  size_t live_sessions_locked() const {
    size_t n = 0;
    for (const auto& w : sessions) {
      if (auto s = w.lock(); s && s->stats().open) ++n;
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
  require(options.max_image_size >= 2 && options.max_image_size <= 8192, "--max-image-size must be in [2, 8192]");
  require(options.max_levels >= 0 && options.max_levels <= 16, "--max-levels must be in [0, 16]");
  require(options.queue_cap_bytes >= 2 * options.control_reserve_bytes && options.queue_cap_bytes <= (size_t{1} << 31),
          "--queue-cap must be at least twice the control reserve and at most 2 GiB");
  require(options.chunk_bytes == 0 || (options.chunk_bytes >= 256 && options.chunk_bytes <= options.queue_cap_bytes),
          "--chunk-bytes must be 0 (whole bands) or in [256, queue cap]");
  require(options.max_requests_per_second > 0 && options.request_burst >= 1, "request rate limits must be positive");
  require(options.hello_timeout_s > 0 && options.idle_timeout_s > 0 && options.read_timeout_s > 0,
          "timeouts must be positive");
  if (!options.log) {
    options.log = [](const std::string& line) {
      std::fprintf(stderr, "%s\n", line.c_str());
      std::fflush(stderr);
    };
  }
  LinkShaper check(options.link);  // validates the shape
  (void)check;
  impl_->context.datasets = std::move(datasets);
  impl_->context.log = options.log;
  impl_->context.options = std::move(options);
}

StreamServer::~StreamServer() { stop(0); }

void StreamServer::Impl::accept_next() {
  acceptor->async_accept([this](boost::system::error_code ec, tcp::socket socket) {
    if (ec) {
      if (ec != asio::error::operation_aborted && context.log) {
        context.log("accept failed: " + ec.message());
      }
      if (ec == asio::error::operation_aborted || !acceptor->is_open()) return;
      accept_next();
      return;
    }
    auto strand = asio::make_strand(io);
    std::shared_ptr<Session> session;
    bool busy = false;
    {
      std::lock_guard lock(mutex);
      std::erase_if(sessions, [](const std::weak_ptr<Session>& w) { return w.expired(); });
      busy = live_sessions_locked() >= static_cast<size_t>(context.options.max_sessions);
      session = std::make_shared<Session>(std::move(socket), strand, context, next_id++);
      sessions.push_back(session);
    }
    if (busy) {
      session->start(v1::ERROR_SERVER_BUSY,
                     "server busy: " + std::to_string(context.options.max_sessions) + " sessions");
    } else {
      session->start();
    }
    accept_next();
  });
}

void StreamServer::start() {
  Impl& m = *impl_;
  require(!m.started, "stream server started twice");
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
  m.acceptor->open(endpoint.protocol(), ec);
  if (!ec) m.acceptor->set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) m.acceptor->bind(endpoint, ec);
  if (!ec) m.acceptor->listen(asio::socket_base::max_listen_connections, ec);
  require(!ec, "cannot listen on " + o.bind + ":" + std::to_string(o.port) + ": " + ec.message());
  port_ = m.acceptor->local_endpoint().port();
  m.bound = m.acceptor->local_endpoint().address();

  const int workers = o.workers > 0 ? o.workers : std::max(1u, std::thread::hardware_concurrency());
  m.pool = std::make_unique<asio::thread_pool>(workers);
  m.context.pool = m.pool.get();
  m.guard.emplace(m.io.get_executor());
  m.started = true;
  m.accept_next();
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
  while (session_count() > 0 && std::chrono::steady_clock::now() < until) {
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

size_t StreamServer::session_count() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->live_sessions_locked();
}

}  // namespace fwvr
