#include "common/tls.h"

#include <openssl/err.h>
#include <openssl/ssl.h>
#include <openssl/x509_vfy.h>

#include <boost/asio/ip/address.hpp>
#include <boost/asio/ssl/error.hpp>

namespace fwvr {

namespace asio = boost::asio;
namespace ssl = boost::asio::ssl;

namespace {

// OpenSSL's reason for the error on top of its queue ("" when none).
std::string openssl_reason() {
  const unsigned long e = ERR_peek_last_error();
  ERR_clear_error();
  if (e == 0) return {};
  const char* r = ERR_reason_error_string(e);
  return r ? std::string(r) : "OpenSSL error " + std::to_string(e);
}

// TLS 1.2 is the oldest version either side speaks (1.0 and 1.1 are
// deprecated by RFC 8996); compression off (CRIME).
void restrict_versions(ssl::context& c) {
  c.set_options(ssl::context::default_workarounds | ssl::context::no_sslv2 | ssl::context::no_sslv3 |
                ssl::context::no_tlsv1 | ssl::context::no_tlsv1_1 | ssl::context::no_compression);
  SSL_CTX_set_min_proto_version(c.native_handle(), TLS1_2_VERSION);
}

}  // namespace

std::shared_ptr<ssl::context> make_server_tls_context(const std::string& cert_file, const std::string& key_file) {
  require(!cert_file.empty() && !key_file.empty(), "TLS needs both --tls-cert and --tls-key");
  auto c = std::make_shared<ssl::context>(ssl::context::tls_server);
  restrict_versions(*c);
  SSL_CTX* native = c->native_handle();
  ERR_clear_error();
  if (SSL_CTX_use_certificate_chain_file(native, cert_file.c_str()) != 1) {
    throw Error("--tls-cert " + cert_file + ": cannot load a PEM certificate chain: " + openssl_reason());
  }
  if (SSL_CTX_use_PrivateKey_file(native, key_file.c_str(), SSL_FILETYPE_PEM) != 1) {
    throw Error("--tls-key " + key_file + ": cannot load a PEM private key: " + openssl_reason());
  }
  if (SSL_CTX_check_private_key(native) != 1) {
    throw Error("--tls-key " + key_file + " does not belong to the certificate in --tls-cert " + cert_file + ": " +
                openssl_reason());
  }
  return c;
}

std::shared_ptr<ssl::context> make_client_tls_context(const std::string& ca_file) {
  auto c = std::make_shared<ssl::context>(ssl::context::tls_client);
  restrict_versions(*c);
  ERR_clear_error();
  if (ca_file.empty()) {
    if (SSL_CTX_set_default_verify_paths(c->native_handle()) != 1) {
      throw Error("cannot load the system's CA certificates: " + openssl_reason());
    }
  } else if (SSL_CTX_load_verify_locations(c->native_handle(), ca_file.c_str(), nullptr) != 1) {
    throw Error("--tls-ca " + ca_file + ": cannot load PEM CA certificates: " + openssl_reason());
  }
  c->set_verify_mode(ssl::verify_peer);
  return c;
}

bool is_ip_literal(const std::string& host) {
  boost::system::error_code ec;
  asio::ip::make_address(host, ec);
  return !ec;
}

void Transport::expect_server_name(const std::string& name) {
  SSL* s = tls_->native_handle();
  X509_VERIFY_PARAM* param = SSL_get0_param(s);
  // "*.example.org" matches one whole label, never "w*.example.org".
  X509_VERIFY_PARAM_set_hostflags(param, X509_CHECK_FLAG_NO_PARTIAL_WILDCARDS);
  if (is_ip_literal(name)) {
    require(X509_VERIFY_PARAM_set1_ip_asc(param, name.c_str()) == 1, "TLS: cannot verify IP address " + name);
    return;
  }
  require(X509_VERIFY_PARAM_set1_host(param, name.c_str(), name.size()) == 1, "TLS: cannot verify host name " + name);
  require(SSL_set_tlsext_host_name(s, name.c_str()) == 1, "TLS: cannot send SNI " + name);
}

bool tls_peer_closed(const boost::system::error_code& ec) {
  if (ec == asio::error::eof || ec == ssl::error::stream_truncated) return true;
  return ec.category() == asio::error::get_ssl_category() &&
         ERR_GET_REASON(static_cast<unsigned long>(ec.value())) == SSL_R_UNEXPECTED_EOF_WHILE_READING;
}

bool peer_not_tls(const boost::system::error_code& ec) {
  if (ec.category() != asio::error::get_ssl_category()) return false;
  // What OpenSSL says when the first bytes are not a TLS record: a
  // plaintext fwvr frame, HTTP, or garbage.
  const int reason = ERR_GET_REASON(static_cast<unsigned long>(ec.value()));
  return reason == SSL_R_WRONG_VERSION_NUMBER || reason == SSL_R_HTTP_REQUEST || reason == SSL_R_HTTPS_PROXY_REQUEST ||
         reason == SSL_R_UNKNOWN_PROTOCOL || reason == SSL_R_PACKET_LENGTH_TOO_LONG ||
         reason == SSL_R_RECORD_LENGTH_MISMATCH;
}

std::string describe_tls_failure(const boost::system::error_code& ec, SSL* ssl) {
  std::string text = ec.message();
  if (ssl) {
    const long verify = SSL_get_verify_result(ssl);
    if (verify != X509_V_OK) text += " (" + std::string(X509_verify_cert_error_string(verify)) + ")";
  }
  if (peer_not_tls(ec)) {
    text += ": the peer does not speak TLS (a plaintext client or server?)";
  } else if (tls_peer_closed(ec)) {
    text = "connection closed during the TLS handshake (" + ec.message() + ")";
  }
  return text;
}

}  // namespace fwvr
