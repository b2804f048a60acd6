// Streamed coded views (protocol v5, server/session.h): a whole-stream
// request's header and first packets leave while the pool task still codes
// the rest. A pool hook holds the encode between two batches, so "before the
// encode ends" is an order of events, not a timing: the client has the open
// header and a packet while the encode is held. The same view's bytes through
// a version-4 client (the header after the whole encode) are the reference.

#include <catch2/catch.hpp>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/write.hpp>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <optional>
#include <mutex>
#include <string>
#include <thread>

#include "client/stream_client.h"
#include "common/wire.h"
#include "render/image_metrics.h"
#include "server/session.h"
#include "server/stream_server.h"
#include "tests/support/pool_gate.h"
#include "tests/support/stream_fixture.h"
#include "tests/support/tampering_proxy.h"

using namespace fwvr;
using namespace std::chrono_literals;
using fwvr::testing::direct_image;
using Server = fwvr::testing::TestServer;
using fwvr::testing::Gate;
using fwvr::testing::OpenAtExit;

namespace {

ViewParams view(Vec3 d, int size, int levels) { return fwvr::testing::fit_view(d, size, levels, "cdf97"); }


// Counts the "coded_batch" hook calls of one request and holds the encode at
// batch number `hold_at` (0: never).
struct BatchHook {
  std::atomic<uint64_t> request{1};
  int hold_at = 0;
  std::atomic<int> batches{0};
  Gate gate;
  void install(StreamServerOptions& o) {
    o.pool_hook = [this](const char* what, uint64_t id) {
      if (std::string(what) != "coded_batch" || id != request) return;
      if (++batches == hold_at) gate.wait_here();
    };
  }
};


struct Recorded {
  ViewSummary summary;
  std::vector<v1::CodedPacket> packets;
  std::string bytes;  // the payloads in order
  bool done = false;
};

// Polls until view `id` is done (or 20 s), recording its packets; `stop`
// ends the loop early (checked after each message).
Recorded record(StreamClient& c, uint64_t id, const std::function<bool(const Recorded&)>& stop = {}) {
  Recorded r;
  const auto until = std::chrono::steady_clock::now() + 20s;
  while (std::chrono::steady_clock::now() < until) {
    auto m = c.poll(100ms, [&](const StageEvent& e) { r.summary.final_image = *e.image; });
    if (m) {
      if (m->has_packet() && m->packet().request_id() == id) {
        r.packets.push_back(m->packet());
        r.bytes += m->packet().payload();
      }
      if (m->has_view_header() && m->view_header().request_id() == id) r.summary.header = m->view_header();
      if (m->has_error()) FAIL("server error: " << m->error().message());
      if (m->has_view_done() && m->view_done().request_id() == id) {
        r.summary.done = m->view_done();
        r.done = true;
        break;
      }
    }
    if (stop && stop(r)) break;
  }
  return r;
}

StreamClientOptions with_version(StreamClientOptions o, uint32_t version) {
  o.max_version = version;
  return o;
}

}  // namespace

TEST_CASE("a v5 whole-stream view: the open header and first packet leave while the encode is held, the same bytes as v4", "[session][streamed]") {
  BatchHook hook;
  hook.hold_at = 2;  // the first batch (one packet) has been posted, the second waits
  StreamServerOptions o;
  hook.install(o);
  Server s(o);
  OpenAtExit open_at_exit{hook.gate};
  const ViewParams p = view({1, 0.3, 0.2}, 128, 3);

  StreamClient c(with_version(s.client(), kFirstStreamedVersion));
  c.connect();
  CHECK(c.server_hello().version() == kFirstStreamedVersion);
  c.open_dataset("phantom");
  const uint64_t id = c.request_view(p);
  REQUIRE(id == hook.request.load());
  REQUIRE(hook.gate.wait_entered());
  // The encode is held at its second batch: the header and the first packet arrive all the same.
  const Recorded early = record(c, id, [](const Recorded& r) { return !r.packets.empty(); });
  REQUIRE_FALSE(early.packets.empty());
  CHECK(hook.batches.load() == 2);
  const v1::ViewHeader& h = early.summary.header;
  REQUIRE(h.request_id() == id);
  CHECK(h.coding() == v1::CODING_EMBEDDED);
  CHECK(h.stream_open());
  CHECK(h.stream_bytes() == 0);
  CHECK(h.stream_packets() == 0);
  CHECK(h.stop_offset() == 0);
  CHECK(h.resume_offset() == 0);
  CHECK(early.packets.front().offset() == 0);
  hook.gate.release();
  Recorded rest = record(c, id);
  REQUIRE(rest.done);
  CHECK(hook.batches.load() > 2);
  const std::string streamed = early.bytes + rest.bytes;
  const v1::ViewDone& done = rest.summary.done;
  CHECK(done.stop() == v1::STOP_END);
  CHECK(done.stream_bytes() == streamed.size());
  CHECK(done.stream_end() == streamed.size());
  CHECK(done.stream_packets() == early.packets.size() + rest.packets.size());
  CHECK(done.packets_sent() == done.stream_packets());

  // A version-4 client: the header after the whole encode, with the
  // stream's length, no batch hook, and the same bytes and packets.
  const int batches_v5 = hook.batches;
  StreamClient old(with_version(s.client(), 4));
  old.connect();
  CHECK(old.server_hello().version() == 4);
  old.open_dataset("phantom");
  const Recorded ref = record(old, old.request_view(p));
  REQUIRE(ref.done);
  CHECK(hook.batches.load() == batches_v5);  // not streamed (its request is 1 too)
  const v1::ViewHeader& rh = ref.summary.header;
  CHECK_FALSE(rh.stream_open());
  CHECK(rh.stream_bytes() == streamed.size());
  CHECK(rh.stop_offset() == rh.stream_bytes());
  CHECK(rh.stream_packets() == done.stream_packets());
  CHECK(rh.stream_key() == h.stream_key());
  CHECK(rh.layout() == h.layout());
  CHECK(ref.summary.done.stream_bytes() == 0);  // a closed header's ViewDone carries no length
  CHECK(ref.bytes == streamed);
  std::vector<v1::CodedPacket> all = early.packets;
  all.insert(all.end(), rest.packets.begin(), rest.packets.end());
  REQUIRE(all.size() == ref.packets.size());
  for (size_t i = 0; i < all.size(); ++i) {
    INFO("packet " << i);
    CHECK(all[i].index() == ref.packets[i].index());
    CHECK(all[i].offset() == ref.packets[i].offset());
    CHECK(all[i].steps() == ref.packets[i].steps());
    CHECK(all[i].psnr_db() == ref.packets[i].psnr_db());
  }
  // The same picture, and the engine's direct one.
  CHECK(psnr(rest.summary.final_image, ref.summary.final_image) >= 100);
  CHECK(psnr(rest.summary.final_image, direct_image(ref.summary.header)) >= 60);

  // render() (receive_view) fills the open header's length in from the ViewDone.
  const ViewSummary again = c.render(view({1, 0.3, 0.21}, 128, 3));
  CHECK(again.header.stream_open());
  CHECK(again.header.stream_bytes() == again.done.stream_bytes());
  CHECK(again.header.stop_offset() == again.done.stream_end());
  CHECK(again.done.stream_bytes() > 0);
}

TEST_CASE("v5: budgeted and target requests and a repeated view are not streamed", "[session][streamed]") {
  BatchHook hook;
  StreamServerOptions o;
  hook.install(o);
  Server s(o);
  StreamClient c(with_version(s.client(), kFirstStreamedVersion));
  c.connect();
  c.open_dataset("phantom");
  // Three directions, so that no request is served from another's kept stream.
  ViewParams p = view({1, 0.3, 0.2}, 128, 3);
  p.byte_budget = 3000;
  hook.request = 1;
  const ViewSummary b = c.render(p);
  CHECK_FALSE(b.header.stream_open());
  CHECK(b.done.stop() == v1::STOP_BUDGET);
  p = view({1, 0.35, 0.2}, 128, 3);
  p.target_psnr_db = 30;
  hook.request = 2;
  const ViewSummary t = c.render(p);
  CHECK_FALSE(t.header.stream_open());
  CHECK(t.done.stop() == v1::STOP_TARGET);
  CHECK(hook.batches.load() == 0);
  // The whole stream, streamed once; the same request again comes from the
  // kept stream (resume off: all of it again), with a closed header.
  p = view({1, 0.4, 0.2}, 128, 3);
  p.resume = false;
  hook.request = 3;
  const ViewSummary whole = c.render(p);
  CHECK(whole.header.stream_open());
  const int batches = hook.batches;
  CHECK(batches > 0);
  hook.request = 4;
  const ViewSummary repeat = c.render(p);
  CHECK_FALSE(repeat.header.stream_open());
  CHECK(repeat.done.quantise_ms() == 0);  // nothing encoded
  CHECK(repeat.header.stream_bytes() == whole.done.stream_bytes());
  CHECK(hook.batches.load() == batches);
  CHECK(psnr(repeat.final_image, whole.final_image) >= 100);
}

TEST_CASE("v5 resume: the settled view after an interacting one streams from the bytes the client holds", "[session][streamed][resume]") {
  Server s;
  StreamClient c(with_version(s.client(), kFirstStreamedVersion));
  c.connect();
  c.open_dataset("phantom");
  ViewParams p = view({1, 0.45, 0.25}, 128, 3);
  p.interacting = true;  // the server's default budget
  const Recorded drag = record(c, c.request_view(p));
  REQUIRE(drag.done);
  CHECK_FALSE(drag.summary.header.stream_open());
  const uint64_t held = drag.summary.done.stream_end();
  REQUIRE(held > 0);
  p.interacting = false;
  const Recorded settled = record(c, c.request_view(p));
  REQUIRE(settled.done);
  CHECK(settled.summary.header.stream_open());
  CHECK(settled.summary.header.resume_offset() == held);
  REQUIRE_FALSE(settled.packets.empty());
  CHECK(settled.packets.front().offset() == held);  // nothing the client has
  CHECK(held + settled.bytes.size() == settled.summary.done.stream_bytes());

  StreamClient fresh(with_version(s.client(), 4));
  fresh.connect();
  fresh.open_dataset("phantom");
  const Recorded whole = record(fresh, fresh.request_view(p));
  CHECK(whole.summary.header.stream_bytes() == settled.summary.done.stream_bytes());
  CHECK(whole.bytes.substr(held) == settled.bytes);
  CHECK(psnr(settled.summary.final_image, whole.summary.final_image) >= 100);
}

TEST_CASE("v5: a superseding request or a cancel stops a streamed encode within a batch", "[session][streamed]") {
  for (const bool cancel : {false, true}) {
    INFO((cancel ? "cancel" : "supersede"));
    BatchHook hook;
    hook.hold_at = 2;
    StreamServerOptions o;
    hook.install(o);
    Server s(o);
    OpenAtExit open_at_exit{hook.gate};
    StreamClient c(with_version(s.client(), kFirstStreamedVersion));
    c.connect();
    c.open_dataset("phantom");
    const uint64_t first = c.request_view(view({1, 0.3, 0.2}, 128, 3));
    REQUIRE(hook.gate.wait_entered());
    const Recorded early = record(c, first, [](const Recorded& r) { return !r.packets.empty(); });
    REQUIRE(early.summary.header.stream_open());
    REQUIRE(early.packets.size() == 1);  // the first batch
    uint64_t second = 0;
    if (cancel) {
      c.cancel(first);
    } else {
      second = c.request_view(view({0, 1, 0.2}, 64, 2));
    }
    // The session flags the job when the message arrives; the held task then
    // sees it after its hook.
    std::this_thread::sleep_for(200ms);
    hook.gate.release();
    if (cancel) {
      const Recorded r = record(c, first);
      REQUIRE(r.done);
      CHECK(r.summary.done.cancelled());
      CHECK(r.packets.empty());  // the held batch was never queued
      second = c.request_view(view({0, 1, 0.2}, 64, 2));
    }
    const Recorded next = record(c, second);
    REQUIRE(next.done);
    CHECK(next.summary.done.stop() == v1::STOP_END);
    CHECK(psnr(next.summary.final_image, direct_image(next.summary.header)) >= 60);
    // The encode of the first view stopped at the held batch: no third.
    CHECK(hook.batches.load() == 2);
    const auto stats = s.server->session_stats();
    REQUIRE(stats.size() == 1);
    CHECK(stats.front().max_stale_frames <= 1);
  }
}

using fwvr::testing::TamperingProxy;

TEST_CASE("v5: an open view that lies about its end or loses a packet ends with a clear error, the session goes on", "[session][streamed][invalid]") {
  Server s;
  const ViewParams p = view({1, 0.3, 0.2}, 128, 3);
  struct Case {
    const char* name;
    TamperingProxy::Tamper tamper;
    const char* message;
  };
  const std::vector<Case> cases = {
      {"a length in an open header",
       [](v1::ServerMessage& m) {
         if (m.has_view_header() && m.view_header().request_id() == 1) m.mutable_view_header()->set_stream_bytes(600);
         return true;
       },
       "open header"},
      {"a ViewDone past the bytes sent",
       [](v1::ServerMessage& m) {
         if (m.has_view_done() && m.view_done().request_id() == 1) {
           m.mutable_view_done()->set_stream_bytes(m.view_done().stream_bytes() + 600);
           m.mutable_view_done()->set_stream_end(m.view_done().stream_end() + 600);
         }
         return true;
       },
       "packets missing"},
      {"a packet dropped",
       [](v1::ServerMessage& m) { return !(m.has_packet() && m.packet().request_id() == 1 && m.packet().index() == 3); },
       "coded view"},
  };
  for (const Case& t : cases) {
    INFO(t.name);
    TamperingProxy proxy(s.server->port(), t.tamper);
    StreamClient c(with_version(Server::client_at(proxy.port()), kFirstStreamedVersion));
    c.connect();
    c.open_dataset("phantom");
    std::string what;
    try {
      c.render(p);  // request 1: tampered
    } catch (const ProtocolError& e) {
      CHECK(e.code() == v1::ERROR_BAD_FRAME);
      CHECK_FALSE(e.fatal());
      CHECK(e.request_id() == 1);
      what = e.what();
    }
    CHECK(what.find(t.message) != std::string::npos);
    UNSCOPED_INFO(t.name << ": " << what);
    CHECK(c.connected());
    ViewParams q = p;
    q.direction = {0.3, 1, 0.2};
    const ViewSummary v = c.render(q);  // request 2 passes untouched
    CHECK(v.header.stream_open());
    CHECK(psnr(v.final_image, direct_image(v.header)) >= 60);
  }
}
