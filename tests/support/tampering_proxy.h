#pragma once
// A man in the middle between a client and the real server, for hostile
// server-side input: client bytes go up unchanged; server frames are decoded,
// passed through `tamper` (which may change the message; false drops it) and
// re-encoded. Ends when either side closes.

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/write.hpp>

#include <cstdint>
#include <exception>
#include <functional>
#include <thread>

#include "common/wire.h"

namespace fwvr::testing {

class TamperingProxy {
 public:
  using Tamper = std::function<bool(v1::ServerMessage&)>;
  TamperingProxy(uint16_t server_port, Tamper tamper)
      : acceptor_(io_, boost::asio::ip::tcp::endpoint(boost::asio::ip::make_address("127.0.0.1"), 0)),
        client_(io_), server_(io_), tamper_(std::move(tamper)) {
    namespace asio = boost::asio;
    thread_ = std::thread([this, server_port] {
      try {
        acceptor_.accept(client_);
        server_.connect(asio::ip::tcp::endpoint(asio::ip::make_address("127.0.0.1"), server_port));
        up_ = std::thread([this] {
          char b[4096];
          try {
            for (;;) asio::write(server_, asio::buffer(b, client_.read_some(asio::buffer(b))));
          } catch (const std::exception&) {
          }
          boost::system::error_code ec;
          server_.shutdown(asio::ip::tcp::socket::shutdown_both, ec);
        });
        FrameDecoder decoder(64 << 20);
        v1::ServerMessage m;
        char b[4096];
        for (;;) {
          decoder.feed(b, server_.read_some(asio::buffer(b)));
          while (decoder.next(m))
            if (tamper_(m)) asio::write(client_, asio::buffer(encode_frame(m, 64 << 20)));
        }
      } catch (const std::exception&) {
      }
      boost::system::error_code ec;
      client_.shutdown(asio::ip::tcp::socket::shutdown_both, ec);
    });
  }
  ~TamperingProxy() {
    boost::system::error_code ec;
    client_.shutdown(boost::asio::ip::tcp::socket::shutdown_both, ec);
    server_.shutdown(boost::asio::ip::tcp::socket::shutdown_both, ec);
    thread_.join();
    if (up_.joinable()) up_.join();
  }
  uint16_t port() const { return acceptor_.local_endpoint().port(); }

 private:
  boost::asio::io_context io_;
  boost::asio::ip::tcp::acceptor acceptor_;
  boost::asio::ip::tcp::socket client_, server_;
  Tamper tamper_;
  std::thread thread_, up_;
};

}  // namespace fwvr::testing
