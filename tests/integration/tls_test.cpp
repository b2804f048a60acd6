// TLS of the stream (issue #11; common/tls.h, docs/protocol.md "TLS"): an
// in-process StreamServer with a certificate this test makes (openssl
// command, tests/support/test_certificates.h) and StreamClients that verify
// it, or fail to. Every wait is bounded by a client timeout or a server
// deadline; the only time checks are lower bounds (timers never fire early)
// and the deadline of a stalled handshake, with generous slack.

#include <catch2/catch.hpp>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>

#include <openssl/ssl.h>

#include <chrono>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "client/reconnecting_client.h"
#include "client/stream_client.h"
#include "common/tls.h"
#include "common/wire.h"
#include "server/stream_server.h"
#include "tests/support/program_run.h"
#include "tests/support/stream_fixture.h"
#include "tests/support/test_certificates.h"

using namespace fwvr;
using namespace std::chrono_literals;
using fwvr::testing::fit_view;
using fwvr::testing::TestServer;

namespace {

using Clock = std::chrono::steady_clock;

const fwvr::testing::TestCertificates& certs() {
  static const auto c = fwvr::testing::make_test_certificates(fwvr::testing::temp_path("fwvr_tls_test", "certs"));
  return c;
}

StreamServerOptions tls_options(StreamServerOptions o = {}) {
  o.tls_cert_file = certs().server_cert;
  o.tls_key_file = certs().server_key;
  return o;
}

// A client of `s` over TLS trusting `ca` (the test CA unless given).
StreamClientOptions tls_client(const TestServer& s, const std::string& ca = {}) {
  StreamClientOptions c = s.client();
  c.tls.enabled = true;
  c.tls.ca_file = ca.empty() ? certs().ca_cert : ca;
  return c;
}

bool contains(const std::string& text, const std::string& what) { return text.find(what) != std::string::npos; }

void check_serves(const StreamClientOptions& options) {
  StreamClient c(options);
  c.connect();
  c.open_dataset("phantom");
  const ViewSummary v = c.render(fit_view({0, 1, 0}, 32, 2, "haar", "raw"));
  CHECK(v.stages.size() == 3);
}

// The server's log as one text.
std::string log_text(const TestServer& s) {
  std::string out;
  for (const auto& l : s.log->lines()) out += l + "\n";
  return out;
}

// Waits (up to 10 s) until `s` has `n` sessions open, refused ones included.
void wait_sessions(const TestServer& s, size_t n) {
  const auto until = Clock::now() + 10s;
  while (s.server->session_count() != n && Clock::now() < until) std::this_thread::sleep_for(5ms);
  REQUIRE(s.server->session_count() == n);
}

// Seconds since `t`.
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// One hello from local address `source` with `token`, plaintext; the reply
// and the seconds it took.
struct HelloResult {
  v1::ServerMessage reply;
  double seconds = 0;
};
HelloResult raw_hello(uint16_t port, const std::string& source, const std::string& token) {
  namespace asio = boost::asio;
  asio::io_context io;
  asio::ip::tcp::socket socket(io);
  socket.open(asio::ip::tcp::v4());
  socket.bind({asio::ip::make_address(source), 0});
  socket.connect({asio::ip::make_address("127.0.0.1"), port});
  v1::ClientMessage m;
  m.mutable_hello()->set_max_version(kProtocolVersion);
  m.mutable_hello()->set_token(token);
  const auto start = Clock::now();
  asio::write(socket, asio::buffer(encode_frame(m, kMaxClientFrameBytes)));
  FrameDecoder decoder(kDefaultMaxServerFrameBytes);
  HelloResult r;
  char buf[4096];
  for (;;) {
    boost::system::error_code ec;
    const size_t n = socket.read_some(asio::buffer(buf), ec);
    if (n) decoder.feed(buf, n);
    if (decoder.next(r.reply)) break;
    REQUIRE(!ec);  // the server answers before it closes
  }
  r.seconds = since(start);
  return r;
}

}  // namespace

TEST_CASE("TLS views are bit-identical to plaintext ones", "[stream][tls]") {
  TestServer plain;
  TestServer tls(tls_options());
  for (const std::string coding : {"raw", "embedded"}) {
    for (const Vec3 d : {Vec3{0, 1, 0}, Vec3{1, 0.5, -0.25}}) {
      INFO("coding " << coding << " direction " << d[0] << "," << d[1] << "," << d[2]);
      const ViewParams p = fit_view(d, 64, 3, "haar", coding);
      StreamClient a(plain.client()), b(tls_client(tls));
      a.connect();
      b.connect();
      a.open_dataset("phantom");
      b.open_dataset("phantom");
      const ViewSummary va = a.render(p), vb = b.render(p);
      REQUIRE(va.final_image.pixels.size() == vb.final_image.pixels.size());
      REQUIRE(!va.final_image.pixels.empty());
      CHECK(std::memcmp(va.final_image.pixels.data(), vb.final_image.pixels.data(),
                        va.final_image.pixels.size() * sizeof(float)) == 0);
      CHECK(va.bytes_received == vb.bytes_received);  // the same frames inside the TLS records
      CHECK(va.stages.size() == vb.stages.size());
    }
  }
}

TEST_CASE("TLS: the server's name is verified: IP address, DNS name, SNI override", "[stream][tls]") {
  TestServer s(tls_options());
  check_serves(tls_client(s));  // 127.0.0.1 is an IP SAN of the certificate
  StreamClientOptions by_name = tls_client(s);
  by_name.host = "localhost";
  check_serves(by_name);
  StreamClientOptions named = tls_client(s);
  named.tls.server_name = "fwvr.test";  // verified and sent as SNI, connected to 127.0.0.1
  check_serves(named);

  named.tls.server_name = "other.test";
  StreamClient wrong(named);
  try {
    wrong.connect();
    FAIL("a certificate for another name was accepted");
  } catch (const TlsVerifyError& e) {
    INFO(e.what());
    CHECK(contains(e.what(), "certificate verify failed"));
    CHECK(contains(e.what(), "hostname mismatch"));
  }
  CHECK_FALSE(wrong.connected());
  check_serves(tls_client(s));  // the server goes on
}

TEST_CASE("TLS: a certificate from another CA is refused, and not retried", "[stream][tls]") {
  TestServer s(tls_options());
  StreamClient c(tls_client(s, certs().other_ca_cert));
  try {
    c.connect();
    FAIL("a certificate of an untrusted CA was accepted");
  } catch (const TlsVerifyError& e) {
    INFO(e.what());
    CHECK(contains(e.what(), "certificate verify failed"));
    CHECK(contains(e.what(), "unable to get local issuer certificate"));
  }
  // The server's side of it: one line naming the client's alert (logged
  // when the server reads the alert, which may be after connect() threw).
  {
    const auto until = Clock::now() + 10s;
    while (!contains(log_text(s), "tlsv1 alert unknown ca") && Clock::now() < until) std::this_thread::sleep_for(5ms);
    const std::string log = log_text(s);
    INFO(log);
    CHECK(contains(log, "TLS handshake failed: tlsv1 alert unknown ca"));
  }
  // The system store does not hold the test CA either.
  StreamClientOptions system_store = tls_client(s);
  system_store.tls.ca_file.clear();
  StreamClient d(system_store);
  CHECK_THROWS_AS(d.connect(), TlsVerifyError);

  RetryPolicy policy;
  policy.attempts = 5;
  policy.initial_delay = 1ms;
  ReconnectingClient r(tls_client(s, certs().other_ca_cert), "phantom", policy, 1);
  CHECK_THROWS_AS(r.render(fit_view({0, 1, 0}, 32, 2)), TlsVerifyError);
  CHECK(r.connections() == 1);
  // With the right CA the reconnecting client streams over TLS.
  ReconnectingClient good(tls_client(s), "phantom", policy, 1);
  CHECK(good.render(fit_view({0, 1, 0}, 32, 2, "haar", "raw")).stages.size() == 3);
  CHECK(good.connections() == 1);
  check_serves(tls_client(s));
}

TEST_CASE("TLS port, plaintext client (and the reverse): a clear error, no hang", "[stream][tls][invalid]") {
  TestServer tls(tls_options());
  const auto start = Clock::now();
  StreamClient plain(tls.client());
  try {
    plain.connect();
    FAIL("a plaintext client got a hello from the TLS port");
  } catch (const ProtocolError& e) {
    INFO(e.what());
    CHECK(v1::ErrorCode_Name(e.code()) == "ERROR_PROTOCOL_STATE");
    CHECK(contains(e.what(), "this port speaks TLS"));
  }
  CHECK(since(start) < 5);  // an answer, not the client's 10 s timeout
  const std::string log = log_text(tls);
  INFO(log);
  CHECK(contains(log, "TLS handshake failed"));
  CHECK(contains(log, "does not speak TLS"));

  TestServer plaintext;
  StreamClient c(tls_client(plaintext));
  const auto start2 = Clock::now();
  try {
    c.connect();
    FAIL("a TLS client completed a handshake with a plaintext server");
  } catch (const Error& e) {
    INFO(e.what());
    CHECK(contains(e.what(), "TLS handshake"));
    CHECK(contains(e.what(), "does not speak TLS"));
  }
  CHECK(since(start2) < 5);
  check_serves(tls_client(tls));
  check_serves(plaintext.client());
}

TEST_CASE("TLS port: garbage after a TLS record header ends that connection only", "[stream][tls][invalid]") {
  TestServer s(tls_options());
  namespace asio = boost::asio;
  asio::io_context io;
  std::string garbage = std::string("\x16\x03\x01\x02\x00", 5);  // a 512-byte handshake record ...
  for (int i = 0; i < 512; ++i) garbage.push_back(static_cast<char>((i * 131 + 7) & 0xff));  // ... of no handshake
  for (int round = 0; round < 3; ++round) {
    asio::ip::tcp::socket sock(io);
    sock.connect({asio::ip::make_address("127.0.0.1"), s.server->port()});
    asio::write(sock, asio::buffer(garbage));
    char buf[256];
    boost::system::error_code ec;
    while (!ec) sock.read_some(asio::buffer(buf), ec);  // whatever the server says, it then closes (bounded: hello deadline)
    CHECK((ec == asio::error::eof || ec == asio::error::connection_reset));
  }
  const std::string log = log_text(s);
  INFO(log);
  CHECK(contains(log, "TLS handshake failed"));
  check_serves(tls_client(s));
}

// (No ';' in test names: catch_discover_tests would split the name there.)
TEST_CASE("TLS handshakes do not block other sessions, a stalled one is closed at the hello deadline and holds "
          "its slot until then",
          "[stream][tls][hardening]") {
  StreamServerOptions o = tls_options();
  o.hello_timeout_s = 1.5;
  o.max_sessions_per_address = 3;
  o.io_threads = 1;  // one io thread: a blocking handshake would stall everything below
  TestServer s(o);
  namespace asio = boost::asio;
  asio::io_context io;
  // Two connections that never send a ClientHello (one byte short of a record for the second).
  asio::ip::tcp::socket silent(io), partial(io);
  silent.connect({asio::ip::make_address("127.0.0.1"), s.server->port()});
  partial.connect({asio::ip::make_address("127.0.0.1"), s.server->port()});
  const auto connected = Clock::now();
  asio::write(partial, asio::buffer(std::string("\x16\x03\x01\x00", 4)));

  // Meanwhile a real client streams a whole view on the same io thread.
  check_serves(tls_client(s));
  wait_sessions(s, 2);  // that client's session has closed: the stalled pair remains
  // The stalled pair and this one fill the per-address cap of 3: a fourth
  // connection is refused with SERVER_BUSY, sent after its handshake.
  StreamClient holder(tls_client(s));
  holder.connect();
  StreamClient fourth(tls_client(s));
  try {
    fourth.connect();
    FAIL("the stalled handshakes held no slots");
  } catch (const ProtocolError& e) {
    CHECK(v1::ErrorCode_Name(e.code()) == "ERROR_SERVER_BUSY");
  }

  // Both stalled connections end at the hello deadline: EOF, nothing sent.
  for (asio::ip::tcp::socket* sock : {&silent, &partial}) {
    char byte = 0;
    boost::system::error_code ec;
    const size_t n = asio::read(*sock, asio::buffer(&byte, 1), ec);
    CHECK(n == 0);
    CHECK(ec == asio::error::eof);
  }
  const double waited = since(connected);
  CHECK(waited >= 1.4);   // not before the deadline (1.5 s, timer resolution aside)
  CHECK(waited < 1.5 + 3);  // and at it, not at some later timeout (3 s of slack for a loaded machine)
  const std::string log = log_text(s);
  INFO(log);
  CHECK(contains(log, "closed before the TLS handshake completed: no hello within the hello timeout"));
  // Their slots are free again: a new client is served.
  holder.close();
  check_serves(tls_client(s));
}

// A TLS client written against OpenSSL alone (no Asio, a blocking socket):
// what docs/protocol.md 1.1 says a client may do, half-close with
// close_notify after its request, and still read the whole stream.
TEST_CASE("TLS half-close: close_notify after the request, then the whole view", "[stream][tls][hardening]") {
  StreamServerOptions o = tls_options();
  o.idle_timeout_s = 5;  // bounds the read loop should the server never close
  TestServer s(o);
  namespace asio = boost::asio;
  asio::io_context io;
  asio::ip::tcp::socket sock(io);
  sock.connect({asio::ip::make_address("127.0.0.1"), s.server->port()});
  SSL_CTX* ctx = SSL_CTX_new(TLS_client_method());
  REQUIRE(ctx != nullptr);
  REQUIRE(SSL_CTX_load_verify_locations(ctx, certs().ca_cert.c_str(), nullptr) == 1);
  SSL_CTX_set_verify(ctx, SSL_VERIFY_PEER, nullptr);
  SSL* ssl = SSL_new(ctx);
  SSL_set_fd(ssl, sock.native_handle());
  REQUIRE(SSL_set1_host(ssl, "fwvr.test") == 1);
  REQUIRE(SSL_connect(ssl) == 1);
  std::string out;
  v1::ClientMessage hello, open, request;
  hello.mutable_hello()->set_max_version(kProtocolVersion);
  open.mutable_open_dataset()->set_name("phantom");
  *request.mutable_view_request() = make_view_request(fit_view({1, 0.2, 0}, 64, 2, "haar", "raw"), 1);
  for (const auto* m : {&hello, &open, &request}) out += encode_frame(*m, kMaxClientFrameBytes);
  REQUIRE(SSL_write(ssl, out.data(), static_cast<int>(out.size())) == static_cast<int>(out.size()));
  CHECK(SSL_shutdown(ssl) == 0);  // close_notify sent, the server's not yet received
  FrameDecoder decoder(kDefaultMaxServerFrameBytes);
  std::vector<v1::ServerMessage> messages;
  char buf[16384];
  for (int n; (n = SSL_read(ssl, buf, sizeof buf)) > 0;) {
    decoder.feed(buf, static_cast<size_t>(n));
    for (v1::ServerMessage m; decoder.next(m);) messages.push_back(m);
  }
  SSL_free(ssl);
  SSL_CTX_free(ctx);
  bool done = false;
  for (const auto& m : messages) {
    CHECK_FALSE(m.has_error());
    if (m.has_view_done()) {
      done = true;
      CHECK(m.view_done().bands_sent() == 7);
    }
  }
  CHECK(done);
  check_serves(tls_client(s));
}

TEST_CASE("a token travels only over TLS unless --allow-plaintext-token", "[stream][tls][invalid]") {
  StreamServerOptions o;
  o.token = "s3cret";
  try {
    StreamServer server(fwvr::testing::phantom_registry(), o);
    FAIL("a server with a token and without TLS was made");
  } catch (const Error& e) {
    CHECK(contains(e.what(), "clear text"));
    CHECK(contains(e.what(), "--allow-plaintext-token"));
  }
  o.allow_plaintext_token = true;
  CHECK_NOTHROW(StreamServer(fwvr::testing::phantom_registry(), o));

  // Over TLS the token is accepted without the flag, and checked.
  StreamServerOptions t = tls_options();
  t.token = "s3cret";
  TestServer s(t);
  StreamClientOptions good = tls_client(s);
  good.token = "s3cret";
  check_serves(good);
  StreamClientOptions bad = tls_client(s);
  bad.token = "guess";
  StreamClient c(bad);
  try {
    c.connect();
    FAIL("a wrong token was accepted");
  } catch (const ProtocolError& e) {
    CHECK(v1::ErrorCode_Name(e.code()) == "ERROR_UNAUTHORISED");
  }

  // Half a TLS setup is an error too.
  StreamServerOptions half;
  half.tls_cert_file = certs().server_cert;
  CHECK_THROWS_WITH(StreamServer(fwvr::testing::phantom_registry(), half), Catch::Contains("both --tls-cert and --tls-key"));
  StreamServerOptions swapped;
  swapped.tls_cert_file = certs().server_key;
  swapped.tls_key_file = certs().server_cert;
  CHECK_THROWS_WITH(StreamServer(fwvr::testing::phantom_registry(), swapped), Catch::Contains("--tls-cert"));
}

TEST_CASE("failed hellos slow down per address, other addresses are unaffected, a success resets",
          "[stream][tls][hardening]") {
  StreamServerOptions o;
  o.token = "s3cret";
  o.allow_plaintext_token = true;  // raw plaintext hellos from two loopback addresses
  o.hello_throttle.initial_delay_s = 0.2;
  o.hello_throttle.max_delay_s = 0.8;
  TestServer s(o);
  const uint16_t port = s.server->port();
  // Failures f = 0, 1, 2, 3, 4 before each hello: waits 0, 0.2, 0.4, 0.8, 0.8 (capped).
  const double expected[] = {0, 0.2, 0.4, 0.8, 0.8};
  for (int i = 0; i < 5; ++i) {
    const HelloResult r = raw_hello(port, "127.0.0.1", "guess" + std::to_string(i));
    INFO("failure " << i << " answered after " << r.seconds << " s");
    REQUIRE(r.reply.has_error());
    CHECK(v1::ErrorCode_Name(r.reply.error().code()) == "ERROR_UNAUTHORISED");
    CHECK(r.seconds >= expected[i] - 0.01);  // a timer never fires early (10 ms: clock granularity)
  }
  // Another address: its first hello is not delayed by 127.0.0.1's failures.
  const HelloResult other = raw_hello(port, "127.0.0.2", "s3cret");
  CHECK(other.reply.has_hello());
  CHECK(other.seconds < 0.8 / 2);  // well below 127.0.0.1's current 0.8 s (half of it as margin for load)
  // The right token from the penalised address waits too (a fast answer
  // would tell a guesser it guessed right), then resets the address.
  const HelloResult right = raw_hello(port, "127.0.0.1", "s3cret");
  CHECK(right.reply.has_hello());
  CHECK(right.seconds >= 0.8 - 0.01);
  const HelloResult after = raw_hello(port, "127.0.0.1", "guess");
  CHECK(after.reply.has_error());
  CHECK(after.seconds < 0.2);  // the first failure after a success: no wait (bound: the initial delay)
}
