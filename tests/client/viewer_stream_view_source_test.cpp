// StreamViewSource (client/viewer/stream_view_source.h), the viewer's link,
// against an in-process server on the 32^3 phantom: a refused view ends its
// ticket with a note and leaves the link usable, so the viewer's next request
// is served (issue: "after any refusal the viewer recovers on the next
// request"); with retries it reconnects after a lost server (fwvr-viewer
// --retries); over TLS it verifies the server's certificate; during a
// pipelined drag on a slow link the next view goes out before the previous
// one ends, and every stage comes under the ticket of its own request.

#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <map>
#include <set>
#include <thread>
#include <vector>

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

namespace {

// Step k of a scripted drag: 128^2, J = 3, haar (as pipelining_test), the
// direction turning a little per step; interacting and pipelined, 100 ms a
// picture, as fwvr-viewer asks while dragging.
fwvr::ViewParams drag_view(int k) {
  fwvr::ViewParams p = fwvr::testing::fit_view({1, 0.3 + 0.02 * k, 0.2}, 128, 3, "haar");
  p.interacting = true;
  p.pipelined = true;
  p.frame_interval_ms = 100;
  return p;
}

}  // namespace

// The viewer's drag over the server's shaper (128 kbit/s, 25 ms each way),
// each request sent as soon as the source says the next one is due (the
// viewer's rule without its throttle). A request goes out while the previous
// view is still arriving (its final stage not yet delivered) and that view
// still completes, under its own ticket and view: with one request in flight
// at a time, or late stages labelled with the newest ticket, this fails. On
// this line a picture is ~1300 bytes (~85 ms) against a ~60 ms round trip,
// so after the first packet the rest drains within a round trip; only the
// first views (rate and round trip unmeasured) wait for their end. No time
// is bounded but the 60 s of the whole drag; the name holds "128 kbit/s",
// which keeps it out of the sanitizer run (scripts/test.sh SANITIZE_EXCLUDE:
// a shaped link's timing).
TEST_CASE("viewer link, pipelined drag at 128 kbit/s: the next view goes out before the previous ends, each stage under its own ticket",
          "[viewer][shaping][pipelining]") {
  fwvr::StreamServerOptions so;
  so.link.kbps = 128;
  so.link.latency_ms = 25;
  TestServer server(so);
  fwvr::StreamSourceOptions o;
  o.port = server.server->port();
  fwvr::StreamViewSource source(o);

  constexpr int kRequests = 16;
  std::map<uint64_t, double> direction_y;  // ticket -> the direction it asked for
  std::set<uint64_t> finished;             // tickets whose final stage arrived
  std::set<uint64_t> overlapped;           // tickets whose successor was requested before their final stage
  std::vector<uint64_t> order;             // ticket of every stage, as delivered
  uint64_t newest = 0;
  int sent = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (!(sent == kRequests && finished.count(newest)) && std::chrono::steady_clock::now() < deadline) {
    // Due is read before the poll: a final stage delivered before it held
    // is in this update, so `overlapped` counts only requests that left
    // while their predecessor's last bytes were still to come.
    const bool due = source.next_view_due();
    const fwvr::SourceUpdate u = source.poll();
    for (const std::string& n : u.notes) FAIL("note: " << n);
    for (const fwvr::StageImage& s : u.stages) {
      order.push_back(s.ticket);
      REQUIRE(direction_y.count(s.ticket));
      CHECK(s.view.direction.y == direction_y.at(s.ticket));
      CHECK(s.stats.interacting);
      CHECK(s.image.width == 128);
      if (s.stats.final) finished.insert(s.ticket);
    }
    if (due && sent < kRequests) {
      if (newest != 0 && !finished.count(newest)) overlapped.insert(newest);
      const fwvr::ViewParams p = drag_view(sent++);
      newest = source.request(p);
      direction_y[newest] = p.direction.y;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  REQUIRE(sent == kRequests);
  REQUIRE_FALSE(source.busy());
  std::string unfinished;
  for (const auto& [t, y] : direction_y)
    if (!finished.count(t)) unfinished += " " + std::to_string(t) + (overlapped.count(t) ? " (overlapped)" : "");
  INFO("overlapped " << overlapped.size() << " of " << kRequests - 1 << ", finished " << finished.size()
                     << ", unfinished:" << unfinished);
  // Every view completed, the overlapped ones included: nothing was superseded.
  CHECK(finished.size() == static_cast<size_t>(kRequests));
  // Most requests overlap here (14 of 15 on a quiet machine); a loaded one
  // measures the rate and round trip less well, so a quarter is asked, where
  // one request in flight at a time gives none.
  CHECK(overlapped.size() >= (kRequests - 1) / 4);
  // No stage of an older request after a newer one's.
  CHECK(std::is_sorted(order.begin(), order.end()));
  const auto stats = server.server->session_stats();
  REQUIRE(stats.size() == 1);
  CHECK(stats.front().max_stale_frames == 0);
}

// The viewer's settled coded views ask for the compact header too
// (StreamClientOptions::compact_headers): the first picture costs ~225
// bytes less than the stream client's default gets for the same view, and
// the picture is the same. Bytes, not times: no shaping.
TEST_CASE("viewer link: a settled coded view comes with the compact header, the same picture in fewer bytes",
          "[viewer][coded]") {
  TestServer server;
  const fwvr::ViewParams view = fwvr::testing::fit_view({1, 0.3, 0.2}, 128, 3, "haar");
  fwvr::StreamClient client(server.client());
  client.connect();
  client.open_dataset("phantom");
  uint64_t client_first_bytes = 0;
  const fwvr::ViewSummary full = client.render(view, [&](const fwvr::StageEvent& e) {
    if (client_first_bytes == 0) client_first_bytes = e.bytes_received;
  });
  REQUIRE(full.header.coding() == fwvr::v1::CODING_EMBEDDED);
  REQUIRE(full.header.bands_size() > 0);  // the whole header

  fwvr::StreamSourceOptions o;
  o.port = server.server->port();
  fwvr::StreamViewSource source(o);
  const uint64_t t = source.request(view);
  std::vector<fwvr::StageImage> stages;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while ((stages.empty() || !stages.back().stats.final) && std::chrono::steady_clock::now() < deadline) {
    fwvr::SourceUpdate u = source.poll();
    for (const std::string& n : u.notes) FAIL("note: " << n);
    for (fwvr::StageImage& s : u.stages) stages.push_back(std::move(s));
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  REQUIRE(!stages.empty());
  REQUIRE(stages.back().stats.final);
  const fwvr::StageImage& first = stages.front();
  const fwvr::StageImage& last = stages.back();
  CHECK(first.ticket == t);
  CHECK(first.stats.coded);
  // Both first pictures are the header and the first packet, whatever the refresh rate.
  INFO("first picture: " << first.stats.bytes << " bytes in the viewer, " << client_first_bytes << " by default");
  CHECK(first.stats.bytes + 150 <= client_first_bytes);
  // What the viewer reads of the header is there.
  CHECK(last.size == static_cast<int>(full.header.size()));
  CHECK(last.pixel_size == full.header.pixel_size());
  CHECK(last.view.levels == static_cast<int>(full.header.levels()));
  CHECK(last.image.pixels == full.final_image.pixels);
}
