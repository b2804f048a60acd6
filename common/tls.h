#pragma once
// Transport security of the streaming protocol (docs/protocol.md, "TLS"):
// OpenSSL contexts for both sides and Transport, the one byte stream a
// Session (server/session.h) and a StreamClient (client/stream_client.h)
// read and write, holding either a plain TCP socket or an Asio SSL stream
// over one. Frames are the same either way; TLS only wraps the bytes.
//
// Design: the choice is made once per connection, at construction, and
// every read and write goes through Transport's async_read_some /
// async_write_some (so asio::async_read / async_write compose on it), which
// pick the plain socket or the SSL stream at run time; there is no second
// copy of the session or client code. An SSL stream allows one outstanding
// read and one outstanding write at the same time, as a socket does, when
// both are started from one strand (the session's reader and writer are).
//
// Versions: TLS 1.2 and 1.3 only (OpenSSL 3.0's defaults otherwise). The
// server presents a PEM certificate chain and key; the client verifies the
// chain against a CA file or the system store and the certificate's name
// against the host it connected to (DNS name, or IP address when the host is
// one), and sends that name as SNI unless it is an IP address (RFC 6066
// forbids IP literals in SNI), so a TLS-aware proxy can route on it
// (HAProxy req.ssl_sni, docs/operations.md).
//
// Ending a connection: the server half-closes TCP after its fatal goodbye
// without a TLS close_notify (sending one would need a read of the peer's
// close_notify concurrent with the session's reader; the protocol's frames
// already tell a complete reply from a cut one). OpenSSL 3.0 reports a peer's
// TCP close without close_notify as "unexpected eof while reading";
// tls_peer_closed() takes it, Asio's stream_truncated and plain EOF as the
// peer having gone.

#include <boost/asio/async_result.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/ssl/context.hpp>
#include <boost/asio/ssl/stream.hpp>

#include <cstddef>
#include <memory>
#include <string>

#include "common/error.h"

namespace fwvr {

// A failed certificate check (wrong CA, wrong name, expired): another try
// with the same settings cannot succeed, so ReconnectingClient does not retry it.
class TlsVerifyError : public Error {
 public:
  using Error::Error;
};

// What a client needs for TLS (fwvr-client and fwvr-viewer --tls, --tls-ca, --tls-name).
struct TlsClientOptions {
  bool enabled = false;
  std::string ca_file;      // PEM CA certificates to trust; "": the system store (/etc/ssl/certs)
  std::string server_name;  // name to verify and send as SNI; "": the host connected to
};

// Server context: certificate chain and private key, both PEM files. Throws
// Error naming the file and OpenSSL's reason (unreadable, not PEM, key does
// not match the certificate).
std::shared_ptr<boost::asio::ssl::context> make_server_tls_context(const std::string& cert_file,
                                                                   const std::string& key_file);
// Client context with peer verification on. Throws Error for a CA file that
// cannot be loaded.
std::shared_ptr<boost::asio::ssl::context> make_client_tls_context(const std::string& ca_file);

// True for an IPv4 or IPv6 address literal (verified as an IP SAN, never sent as SNI).
bool is_ip_literal(const std::string& host);

// True when `ec` means the peer closed the connection (EOF, with or without
// close_notify), as opposed to a broken handshake or record.
bool tls_peer_closed(const boost::system::error_code& ec);
// True when a handshake failed because the peer's bytes were not TLS records.
bool peer_not_tls(const boost::system::error_code& ec);
// One line for a failed handshake: OpenSSL's reason, the verification
// result when certificate checking failed, and a hint when the bytes were
// not TLS (a plaintext peer).
std::string describe_tls_failure(const boost::system::error_code& ec, SSL* ssl);

class Transport {
 public:
  using tcp = boost::asio::ip::tcp;
  using SslStream = boost::asio::ssl::stream<tcp::socket>;
  using executor_type = tcp::socket::executor_type;

  // Not connected yet (a plaintext socket to open later).
  explicit Transport(const executor_type& executor) : plain_(executor) {}
  explicit Transport(tcp::socket socket) : plain_(std::move(socket)) {}
  // TLS over `socket`; `context` must outlive the Transport.
  Transport(tcp::socket socket, boost::asio::ssl::context& context)
      : plain_(socket.get_executor()), tls_(std::make_unique<SslStream>(std::move(socket), context)) {}
  Transport(Transport&&) = default;
  Transport& operator=(Transport&&) = default;

  bool tls() const { return tls_ != nullptr; }
  // The TCP socket (connect, options, cancel, shutdown, close).
  tcp::socket& socket() { return tls_ ? tls_->next_layer() : plain_; }
  const tcp::socket& socket() const { return tls_ ? tls_->next_layer() : plain_; }
  SslStream* ssl_stream() { return tls_.get(); }
  executor_type get_executor() { return socket().get_executor(); }

  // Client side of TLS: SNI (unless `name` is an IP address) and the name the
  // certificate must carry. Call before the handshake.
  void expect_server_name(const std::string& name);

  template <class MutableBuffers, class Token>
  auto async_read_some(const MutableBuffers& buffers, Token&& token) {
    return boost::asio::async_initiate<Token, void(boost::system::error_code, std::size_t)>(
        [this](auto handler, const MutableBuffers& b) {
          if (tls_) {
            tls_->async_read_some(b, std::move(handler));
          } else {
            plain_.async_read_some(b, std::move(handler));
          }
        },
        token, buffers);
  }
  template <class ConstBuffers, class Token>
  auto async_write_some(const ConstBuffers& buffers, Token&& token) {
    return boost::asio::async_initiate<Token, void(boost::system::error_code, std::size_t)>(
        [this](auto handler, const ConstBuffers& b) {
          if (tls_) {
            tls_->async_write_some(b, std::move(handler));
          } else {
            plain_.async_write_some(b, std::move(handler));
          }
        },
        token, buffers);
  }
  // Synchronous forms (the client's sends), for asio::write.
  template <class ConstBuffers>
  std::size_t write_some(const ConstBuffers& buffers, boost::system::error_code& ec) {
    return tls_ ? tls_->write_some(buffers, ec) : plain_.write_some(buffers, ec);
  }
  template <class ConstBuffers>
  std::size_t write_some(const ConstBuffers& buffers) {
    return tls_ ? tls_->write_some(buffers) : plain_.write_some(buffers);
  }
  template <class MutableBuffers>
  std::size_t read_some(const MutableBuffers& buffers, boost::system::error_code& ec) {
    return tls_ ? tls_->read_some(buffers, ec) : plain_.read_some(buffers, ec);
  }
  template <class MutableBuffers>
  std::size_t read_some(const MutableBuffers& buffers) {
    return tls_ ? tls_->read_some(buffers) : plain_.read_some(buffers);
  }
  // TLS handshake (only when tls()).
  template <class Token>
  auto async_handshake(boost::asio::ssl::stream_base::handshake_type side, Token&& token) {
    return tls_->async_handshake(side, std::forward<Token>(token));
  }

 private:
  tcp::socket plain_;             // the connection, or (TLS) an unused closed socket
  std::unique_ptr<SslStream> tls_;
};

}  // namespace fwvr
