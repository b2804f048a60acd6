// libFuzzer harness: a streaming Session (server/session.h) fed a client's
// byte stream. The input is everything one client sends on its connection:
// frames of ClientMessage (hello, list, open, view, cancel) or garbage.
//
// Entry point: Session's public constructor takes a connected stream socket.
// The harness hands it one end of an AF_UNIX socketpair (no network, no
// port, no change to the library), starts it, writes the input into the
// other end, half-closes it and runs the io_context, the client's end
// draining the replies, until the session is gone (every coroutine ended and every pool
// task returned: the last shared_ptr released). So the real reader runs:
// length prefix checked before the body exists, protobuf parse, dispatch,
// hello/version/state checks, dataset names, plan_view's validation of
// every ViewRequest field, the rate limiter, the memory budget, then the
// real compute on the worker pool (slice + FWD, raw bands or the coded
// stream), the send queue, supersede and cancel, and the fatal-error path.
//
// The dataset is the head phantom at 16^3 and views are limited to M <= 32,
// J <= 2, so a view costs milliseconds. An exception leaving a
// handler would reach io_context::run() here and abort the fuzzer.

#include <sys/socket.h>

#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <memory>

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/local/stream_protocol.hpp>
#include <boost/asio/write.hpp>
#include <boost/asio/thread_pool.hpp>

#include <spdlog/sinks/null_sink.h>

#include "common/log.h"
#include "server/dataset_registry.h"
#include "server/phantom.h"
#include "server/session.h"

namespace {

namespace asio = boost::asio;

struct World {
  asio::io_context io;
  asio::executor_work_guard<asio::io_context::executor_type> guard{io.get_executor()};
  asio::thread_pool pool{1};
  fwvr::SessionContext context;
  uint64_t next_id = 1;

  World() {
    auto registry = std::make_shared<fwvr::DatasetRegistry>();
    fwvr::SpectrumOptions spectrum;
    spectrum.threads = 1;
    registry->add("phantom", fwvr::voxelise_phantom({16, 16, 16}), spectrum);
    context.datasets = registry;
    auto& o = context.options;
    o.workers = 1;
    o.job_threads = 1;
    o.max_image_size = 32;
    o.max_levels = 2;
    o.queue_cap_bytes = 256 * 1024;
    o.control_reserve_bytes = 4 * 1024;
    o.chunk_bytes = 512;
    o.memory_budget_bytes = 8 << 20;
    context.pool = &pool;
    // Every log line is built (formatting, escaping, truncation) and dropped.
    const auto sink = std::make_shared<spdlog::sinks::null_sink_mt>();
    context.server_log = fwvr::make_logger("server", spdlog::level::trace, sink);
    context.session_log = fwvr::make_logger("session", spdlog::level::trace, sink);
  }
};

World& world() {
  static World* w = new World();  // never destroyed: libFuzzer exits from inside a run
  return *w;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  World& w = world();
  int fds[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, fds) != 0) std::abort();

  std::weak_ptr<fwvr::Session> alive;
  {
    fwvr::tcp::socket socket(w.io);
    socket.assign(fwvr::tcp::v4(), fds[0]);
    auto session = std::make_shared<fwvr::Session>(std::move(socket), asio::make_strand(w.io), w.context,
                                                   w.next_id++);
    session->start();
    alive = session;
  }
  // The client's end, on the same io_context: write the input, half-close,
  // read (and drop) the replies until the session closes.
  asio::local::stream_protocol::socket peer(w.io);
  peer.assign(asio::local::stream_protocol(), fds[1]);
  asio::async_write(peer, asio::buffer(data, size), [&peer](const boost::system::error_code&, size_t) {
    boost::system::error_code ignored;
    peer.shutdown(asio::socket_base::shutdown_send, ignored);
  });
  std::array<char, 8192> sink;
  std::function<void(const boost::system::error_code&, size_t)> drain = [&](const boost::system::error_code& ec,
                                                                            size_t) {
    if (!ec) peer.async_read_some(asio::buffer(sink), drain);
  };
  peer.async_read_some(asio::buffer(sink), drain);

  // Until the session is gone. run_one_for, not run_one: the last reference
  // may be dropped by a pool thread after its handler ran here.
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (!alive.expired()) {
    w.io.run_one_for(std::chrono::milliseconds(1));
    if (std::chrono::steady_clock::now() > give_up) {
      // Every timeout of the session is longer; a session that outlives
      // this with its input closed is a hang.
      std::fprintf(stderr, "session_fuzzer: session still alive 20 s after its input ended\n");
      std::abort();
    }
  }
  boost::system::error_code ignored;
  peer.close(ignored);
  w.io.poll();  // the peer's aborted read
  return 0;
}
