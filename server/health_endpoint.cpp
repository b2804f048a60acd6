#include "server/health_endpoint.h"

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read_until.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/streambuf.hpp>
#include <boost/asio/write.hpp>

#include <chrono>

#include "common/error.h"

namespace fwvr {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;

namespace {

constexpr size_t kMaxRequestBytes = 4096;
constexpr auto kRequestTimeout = std::chrono::seconds(2);

// One probe: read the request head, answer, close; the timer ends a probe
// that stalls.
struct Probe : std::enable_shared_from_this<Probe> {
  Probe(tcp::socket s, std::string body) : socket(std::move(s)), timer(socket.get_executor()), buffer(kMaxRequestBytes) {
    reply = "HTTP/1.0 200 OK\r\nContent-Type: text/plain\r\nContent-Length: " + std::to_string(body.size()) +
            "\r\nConnection: close\r\n\r\n" + body;
  }
  void start() {
    auto self = shared_from_this();
    timer.expires_after(kRequestTimeout);
    timer.async_wait([self](boost::system::error_code ec) {
      if (!ec) self->socket.close(ec);
    });
    asio::async_read_until(socket, buffer, "\r\n\r\n", [self](boost::system::error_code ec, size_t) {
      if (ec) return self->finish();  // closed, timed out, or over kMaxRequestBytes
      asio::async_write(self->socket, asio::buffer(self->reply),
                        [self](boost::system::error_code, size_t) { self->finish(); });
    });
  }
  void finish() {
    boost::system::error_code ec;
    timer.cancel();
    socket.shutdown(tcp::socket::shutdown_both, ec);
    socket.close(ec);
  }
  tcp::socket socket;
  asio::steady_timer timer;
  asio::streambuf buffer;
  std::string reply;
};

}  // namespace

struct HealthEndpoint::Impl : std::enable_shared_from_this<HealthEndpoint::Impl> {
  explicit Impl(asio::io_context& io) : acceptor(io) {}
  tcp::acceptor acceptor;
  std::function<std::string()> status;
  uint16_t port = 0;

  void accept() {
    auto self = shared_from_this();
    acceptor.async_accept([self](boost::system::error_code ec, tcp::socket socket) {
      if (ec == asio::error::operation_aborted || !self->acceptor.is_open()) return;
      if (!ec) std::make_shared<Probe>(std::move(socket), "ready " + self->status() + "\n")->start();
      self->accept();  // an accept error (e.g. EMFILE) drops that probe only; the balancer retries
    });
  }
};

HealthEndpoint::HealthEndpoint(asio::io_context& io, const std::string& bind, uint16_t port,
                               std::function<std::string()> status)
    : impl_(std::make_shared<Impl>(io)) {
  impl_->status = std::move(status);
  boost::system::error_code ec;
  const auto address = asio::ip::make_address(bind, ec);
  require(!ec, "--health-bind: '" + bind + "' is not an IP address");
  const tcp::endpoint endpoint(address, port);
  impl_->acceptor.open(endpoint.protocol(), ec);
  if (!ec) impl_->acceptor.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) impl_->acceptor.bind(endpoint, ec);
  if (!ec) impl_->acceptor.listen(asio::socket_base::max_listen_connections, ec);
  require(!ec, "cannot listen on " + bind + ":" + std::to_string(port) + " (health port): " + ec.message());
  impl_->port = impl_->acceptor.local_endpoint().port();
  impl_->accept();
}

HealthEndpoint::~HealthEndpoint() { close(); }

uint16_t HealthEndpoint::port() const { return impl_->port; }

void HealthEndpoint::close() {
  boost::system::error_code ec;
  impl_->acceptor.close(ec);
}

}  // namespace fwvr
