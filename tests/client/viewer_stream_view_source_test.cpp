// StreamViewSource (client/viewer/stream_view_source.h), the viewer's link,
// against an in-process server on the 32^3 phantom: a refused view ends its
// ticket with a note and leaves the link usable, so the viewer's next request
// is served (issue: "after any refusal the viewer recovers on the next
// request"); with retries it reconnects after a lost server (fwvr-viewer
// --retries); over TLS it verifies the server's certificate.

#include <catch2/catch.hpp>

#include <chrono>
#include <thread>

#include "client/viewer/stream_view_source.h"
#include "common/tls.h"
#include "tests/support/program_run.h"
#include "tests/support/stream_fixture.h"
#include "tests/support/test_certificates.h"

using fwvr::testing::TestServer;

namespace {

struct Outcome {
  bool final_stage = false;    // the ticket's final stage arrived
  std::string notes;           // every note seen, one per line
};

// Polls until `ticket` is no longer the source's open request (busy() false)
// and its final stage or a note arrived; 20 s at most.
Outcome wait_for(fwvr::StreamViewSource& source, uint64_t ticket) {
  Outcome out;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::chrono::steady_clock::now() < deadline) {
    const fwvr::SourceUpdate u = source.poll();
    for (const std::string& n : u.notes) out.notes += n + "\n";
    for (const fwvr::StageImage& s : u.stages)
      if (s.ticket == ticket && s.stats.final) out.final_stage = true;
    if (!source.busy() && (out.final_stage || !out.notes.empty())) return out;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  FAIL("ticket " << ticket << " neither finished nor was refused in 20 s; notes: " << out.notes);
  return out;
}

fwvr::ViewParams good_view() {
  fwvr::ViewParams p;
  p.direction = {1, 0.3, 0.2};
  p.size = 32;
  p.levels = 2;
  return p;
}

}  // namespace

TEST_CASE("viewer link: after a refused view the next request is served", "[viewer]") {
  TestServer server;
  fwvr::StreamSourceOptions o;
  o.port = server.server->port();
  fwvr::StreamViewSource source(o);

  fwvr::ViewParams too_big = good_view();
  too_big.size = 1 << 14;  // past the server's max_image_size (2048)
  fwvr::ViewParams bad_kernel = good_view();
  bad_kernel.kernel = "no-such-kernel";

  for (const fwvr::ViewParams& refused : {too_big, bad_kernel}) {
    const uint64_t t = source.request(refused);
    const Outcome r = wait_for(source, t);
    INFO(r.notes);
    CHECK_FALSE(r.final_stage);
    CHECK(r.notes.find("server refused the view") != std::string::npos);

    const uint64_t next = source.request(good_view());
    CHECK(next == t + 1);
    const Outcome g = wait_for(source, next);
    INFO(g.notes);
    CHECK(g.final_stage);
  }
}

namespace {

// A server on `port` (0: ephemeral), with TLS from `certs` when given: the
// fixture's TestServer cannot start again on the port it had.
std::unique_ptr<fwvr::StreamServer> start_server(uint16_t port, const fwvr::testing::TestCertificates* certs) {
  fwvr::StreamServerOptions o;
  o.port = port;
  o.workers = 2;
  o.log_sink = std::make_shared<fwvr::LogCapture>();
  if (certs) {
    o.tls_cert_file = certs->server_cert;
    o.tls_key_file = certs->server_key;
  }
  auto s = std::make_unique<fwvr::StreamServer>(fwvr::testing::phantom_registry(), o);
  s->start();
  return s;
}

const fwvr::testing::TestCertificates& certs() {
  static const auto c =
      fwvr::testing::make_test_certificates(fwvr::testing::temp_path("fwvr_viewer_link_test", "certs"));
  return c;
}

}  // namespace

// fwvr-viewer --retries N: the policy of fwvr-client's ReconnectingClient.
// The server is stopped (its SHUTTING_DOWN ends the session) and a view is
// asked for while none listens; a new server on the same port then gets
// that view, from the source's own reconnection. No time is assumed but
// that the restart (milliseconds) takes less than the back-off of 20 tries
// (at least 0.5 x (50 + 100 + ... + 1600 + 14 x 2000) ms = 15.6 s).
TEST_CASE("viewer link with retries: a server restarted between views, the source reconnects and gets the view",
          "[viewer][tls]") {
  for (const bool tls : {false, true}) {
    INFO("TLS: " << tls);
    auto server = start_server(0, tls ? &certs() : nullptr);
    const uint16_t port = server->port();
    fwvr::StreamSourceOptions o;
    o.port = port;
    o.retries = 20;
    o.tls.enabled = tls;
    o.tls.ca_file = tls ? certs().ca_cert : std::string();
    fwvr::StreamViewSource source(o);
    const uint64_t first = source.request(good_view());
    CHECK(wait_for(source, first).final_stage);

    server->stop(2000);
    server.reset();
    fwvr::ViewParams other = good_view();
    other.direction = {0, 1, 0};
    const uint64_t second = source.request(other);
    server = start_server(port, tls ? &certs() : nullptr);
    const Outcome r = wait_for(source, second);
    INFO(r.notes);
    CHECK(r.final_stage);
    CHECK(r.notes.find("link lost") != std::string::npos);
    CHECK(r.notes.find("reconnected") != std::string::npos);
    const uint64_t third = source.request(good_view());
    CHECK(wait_for(source, third).final_stage);
  }
}

TEST_CASE("viewer link without retries: a stopped server ends the link", "[viewer]") {
  auto server = start_server(0, nullptr);
  fwvr::StreamSourceOptions o;
  o.port = server->port();
  fwvr::StreamViewSource source(o);
  const uint64_t first = source.request(good_view());
  CHECK(wait_for(source, first).final_stage);
  server->stop(2000);
  std::string failure;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (failure.empty() && std::chrono::steady_clock::now() < deadline) {
    try {
      source.poll();
    } catch (const fwvr::Error& e) {
      failure = e.what();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  INFO(failure);
  CHECK(!failure.empty());
  CHECK_FALSE(source.busy());
  CHECK_THROWS_AS(source.request(good_view()), fwvr::Error);
}

// The viewer's link over TLS, against a certificate this test makes: the
// view is served when the source trusts the CA that signed it; a source
// trusting another CA fails at once, retries or not (a certificate does not
// change by asking again).
TEST_CASE("viewer link over TLS: served with the right CA, refused with another one", "[viewer][tls]") {
  auto server = start_server(0, &certs());
  fwvr::StreamSourceOptions o;
  o.port = server->port();
  o.tls.enabled = true;
  o.tls.ca_file = certs().ca_cert;
  {
    fwvr::StreamViewSource source(o);
    CHECK(source.info().dataset == "phantom");
    const uint64_t t = source.request(good_view());
    CHECK(wait_for(source, t).final_stage);
  }
  o.tls.ca_file = certs().other_ca_cert;
  o.retries = 5;
  CHECK_THROWS_AS(fwvr::StreamViewSource(o), fwvr::TlsVerifyError);
  o.tls.enabled = false;  // plaintext against the TLS port: refused, not retried into a hang
  o.retries = 0;
  CHECK_THROWS_AS(fwvr::StreamViewSource(o), fwvr::Error);
}
