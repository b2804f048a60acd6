// Pipelined interacting requests (ViewRequest.after_current, protocol v3):
// the next request of a drag queues behind the current interacting view
// instead of superseding it, so the round trip overlaps that view's last
// bytes. On a 128 kbit/s link each view's frames are still in the server's
// queue when the next request arrives (5000 bytes of budget = 0.31 s of line,
// the request arrives 25 ms after the header left), which is what makes the
// difference between keeping and dropping them visible. No time is bounded.

#include <catch2/catch.hpp>

#include <condition_variable>
#include <map>
#include <optional>
#include <mutex>
#include <thread>

#include "client/stream_client.h"
#include "tests/support/stream_fixture.h"

using namespace fwvr;
using namespace std::chrono_literals;
using Server = fwvr::testing::TestServer;

namespace {

ViewParams interacting(Vec3 d, uint64_t budget) {
  ViewParams p = fwvr::testing::fit_view(d, 128, 3, "haar");
  p.interacting = true;
  p.byte_budget = budget;
  return p;
}

StreamServerOptions slow_link() {
  StreamServerOptions o;
  o.link.kbps = 128;
  o.link.latency_ms = 25;  // each way
  return o;
}

// What a client saw of each request id until view `until` was done.
struct Seen {
  std::map<uint64_t, v1::ViewHeader> headers;
  std::map<uint64_t, v1::ViewDone> done;
  std::map<uint64_t, int> last_pictures;      // StageEvents with last = true
  std::map<uint64_t, uint64_t> stream_bytes;  // bytes of the stream held at the view's last picture
  std::vector<uint64_t> frame_order;          // request id of every view frame, in arrival order
};

Seen receive_until(StreamClient& c, uint64_t until) {
  Seen s;
  for (int i = 0; i < 400 && !s.done.count(until); ++i) {
    auto m = c.poll(50ms, [&](const StageEvent& e) {
      if (e.last) {
        s.last_pictures[e.request_id]++;
        s.stream_bytes[e.request_id] = e.stream_bytes;
      }
    });
    if (!m) continue;
    if (m->has_error()) FAIL("server error: " << m->error().message());
    if (m->has_view_header()) {
      s.headers[m->view_header().request_id()] = m->view_header();
      s.frame_order.push_back(m->view_header().request_id());
    }
    if (m->has_packet()) s.frame_order.push_back(m->packet().request_id());
    if (m->has_view_done()) {
      s.done[m->view_done().request_id()] = m->view_done();
      s.frame_order.push_back(m->view_done().request_id());
    }
  }
  return s;
}

// Polls until the header of view `id` has arrived.
void wait_header(StreamClient& c, uint64_t id) {
  for (int i = 0; i < 400; ++i) {
    auto m = c.poll(50ms);
    if (m && m->has_view_header() && m->view_header().request_id() == id) return;
  }
  FAIL("no header of view " << id);
}

}  // namespace

TEST_CASE("pipelined interacting requests at 128 kbit/s queue behind the current view instead of dropping it", "[coded][shaping][pipelining]") {
  Server s(slow_link());
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  const uint64_t first = c.request_view(interacting({1, 0.3, 0.2}, 5000));
  wait_header(c, first);
  // Neither the rate nor the round trip is measured yet: wait for the view.
  CHECK_FALSE(c.next_view_due());

  SECTION("pipelined: the first view completes, then the second follows") {
    ViewParams next = interacting({1, 0.35, 0.2}, 5000);
    next.pipelined = true;
    const uint64_t second = c.request_view(next);
    CHECK_FALSE(c.next_view_due());  // one request ahead at most
    const Seen seen = receive_until(c, second);
    REQUIRE(seen.done.count(first));
    CHECK_FALSE(seen.done.at(first).cancelled());
    CHECK(seen.done.at(first).stop() == v1::STOP_BUDGET);
    // Its last picture was reported under its own id, with every byte the header promised.
    CHECK(seen.last_pictures.count(first) == 1);
    REQUIRE(seen.headers.count(second));
    REQUIRE(seen.stream_bytes.count(first));
    CHECK(seen.stream_bytes.at(first) == seen.done.at(first).stream_end());
    CHECK(seen.last_pictures.count(second) == 1);
    // Frames of the two views never interleave: all of the first, then the second.
    std::vector<uint64_t> order;
    for (uint64_t id : seen.frame_order)
      if (order.empty() || order.back() != id) order.push_back(id);
    CHECK(order == std::vector<uint64_t>{first, second});
    // None of the first view's frames counts as stale at the server.
    const auto stats = s.server->session_stats();
    REQUIRE(stats.size() == 1);
    CHECK(stats.front().max_stale_frames == 0);
    // Both views measured: rate and round trip known, the drag rule can decide.
    CHECK(c.measured_bytes_per_second() > 0);
    CHECK(c.measured_round_trip_ms() > 0);
    CHECK(c.next_view_due());  // the second view is complete
  }

  SECTION("not pipelined: the second request supersedes, the first view never completes") {
    const uint64_t second = c.request_view(interacting({1, 0.35, 0.2}, 5000));
    const Seen seen = receive_until(c, second);
    CHECK_FALSE(seen.done.count(first));
    CHECK_FALSE(seen.last_pictures.count(first));
    CHECK(seen.last_pictures.count(second) == 1);
  }
}

TEST_CASE("a pipelined request supersedes a view that is still computing, and a settled view is never kept", "[coded][pipelining]") {
  // The first view's compute waits on a gate, so it is still running when
  // the pipelined request arrives: nothing of it is queued, it is superseded.
  std::mutex m;
  std::condition_variable cv;
  bool open = false, entered = false;
  StreamServerOptions o;
  o.pool_hook = [&](const char* what, uint64_t id) {
    if (std::string(what) != "compute" || id != 1) return;
    std::unique_lock<std::mutex> lock(m);
    entered = true;
    cv.notify_all();
    cv.wait_for(lock, 10s, [&] { return open; });
  };
  Server s(o);
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  const uint64_t first = c.request_view(interacting({1, 0.3, 0.2}, 4000));
  {
    std::unique_lock<std::mutex> lock(m);
    REQUIRE(cv.wait_for(lock, 10s, [&] { return entered; }));
  }
  ViewParams next = interacting({1, 0.35, 0.2}, 4000);
  next.pipelined = true;
  const uint64_t second = c.request_view(next);
  // The gate opens only once the server has handled the request (its log
  // names the first view superseded).
  for (int i = 0; i < 500 && s.log->count("superseded") == 0; ++i) std::this_thread::sleep_for(10ms);
  REQUIRE(s.log->count("superseded") == 1);
  {
    std::lock_guard<std::mutex> lock(m);
    open = true;
  }
  cv.notify_all();
  const Seen seen = receive_until(c, second);
  CHECK_FALSE(seen.headers.count(first));
  CHECK_FALSE(seen.done.count(first));
  CHECK(seen.last_pictures.count(second) == 1);

}

TEST_CASE("at 128 kbit/s a settled view is superseded even by a pipelined request", "[coded][shaping][pipelining]") {
  Server s(slow_link());
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  // The whole 128^2 stream: seconds of this line, so most of it is still
  // queued when the next request arrives.
  const uint64_t settled = c.request_view(fwvr::testing::fit_view({0, 1, 0.2}, 128, 3, "haar"));
  wait_header(c, settled);
  ViewParams drag = interacting({0, 1, 0.25}, 4000);
  drag.pipelined = true;
  const uint64_t next = c.request_view(drag);
  const Seen seen = receive_until(c, next);
  CHECK(seen.last_pictures.count(next) == 1);
  CHECK_FALSE(seen.done.count(settled));
  CHECK_FALSE(seen.last_pictures.count(settled));
}

TEST_CASE("an interacting coded view's header is compact: no band list, coder, dataset or frame, the same picture", "[coded][pipelining]") {
  Server s;
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  // StreamClient asks for the compact header on interacting requests.
  ViewParams p = interacting({1, 0.3, 0.2}, 2000);
  p.resume = false;
  const ViewSummary compact = c.render(p);
  // The same request with the whole header, as a client that does not ask.
  v1::ClientMessage m;
  *m.mutable_view_request() = make_view_request(p, 100);
  m.mutable_view_request()->set_byte_budget(2000);
  REQUIRE_FALSE(m.view_request().compact_header());
  c.send(m);
  std::optional<v1::ViewHeader> full;
  size_t full_bytes = 0;
  for (int i = 0; i < 200 && !full; ++i) {
    size_t bytes = 0;
    auto r = c.read_message(50ms, &bytes);
    if (r && r->has_view_header()) {
      full = r->view_header();
      full_bytes = bytes;
    }
  }
  REQUIRE(full);
  const v1::ViewHeader& h = compact.header;
  CHECK(h.bands_size() == 0);
  CHECK(h.coder().empty());
  CHECK(h.dataset().empty());
  CHECK_FALSE(h.has_d());
  CHECK_FALSE(h.has_u());
  CHECK_FALSE(h.has_v());
  CHECK(full->bands_size() == 1 + 3 * 3);
  CHECK_FALSE(full->coder().empty());
  CHECK(full->dataset() == "phantom");
  CHECK(full->has_u());
  // What a decoder needs is unchanged.
  CHECK(h.stream_key() == full->stream_key());
  CHECK(h.layout() == full->layout());
  CHECK(h.stop_offset() == full->stop_offset());
  CHECK(h.size() == full->size());
  CHECK(h.levels() == full->levels());
  CHECK(h.finest_level() == full->finest_level());
  CHECK(frame_size(h.ByteSizeLong()) + 150 <= full_bytes);
  // The compact view decoded to a picture.
  CHECK(compact.final_image.width == 128);
  CHECK(compact.done.stop() == v1::STOP_BUDGET);
}

TEST_CASE("at 128 kbit/s next_view_due turns true near the end of a view, not at its start", "[coded][shaping][pipelining]") {
  Server s(slow_link());
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  // Two views measure the rate and the round trip.
  for (double y : {0.3, 0.32}) c.render(interacting({1, y, 0.2}, 4000));
  REQUIRE(c.measured_bytes_per_second() > 0);
  REQUIRE(c.measured_round_trip_ms() > 0);
  // 5000 bytes: ~0.31 s of this line, many round trips. Right after the
  // header the view is not due; after the packet before its last, whose
  // remaining <= 600 bytes take < 40 ms, well under the ~60 ms round trip
  // (25 ms each way plus the server's work), it is, before the view ends.
  const uint64_t id = c.request_view(interacting({1, 0.34, 0.2}, 5000));
  bool header = false, due_at_header = true, due_before_end = false, ended = false;
  for (int i = 0; i < 400 && !ended; ++i) {
    auto m = c.poll(50ms, [&](const StageEvent& e) {
      if (e.request_id == id && e.last) ended = true;
    });
    if (m && m->has_view_header() && m->view_header().request_id() == id) {
      header = true;
      due_at_header = c.next_view_due();
    }
    if (header && !ended && c.next_view_due()) due_before_end = true;
  }
  REQUIRE(ended);
  CHECK_FALSE(due_at_header);
  CHECK(due_before_end);
  CHECK(c.next_view_due());  // complete
}
