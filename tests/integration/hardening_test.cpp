// Hardening tests (issue #11): an in-process StreamServer on 127.0.0.1 and
// clients that misbehave on purpose. Every wait is bounded; no assertion is
// about time.

#include <catch2/catch.hpp>

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>

#include <atomic>
#include <cmath>
#include <condition_variable>
#include <functional>
#include <future>
#include <mutex>
#include <sstream>
#include <thread>

#include "client/stream_client.h"
#include "server/phantom.h"
#include "common/wire.h"
#include "server/quantiser.h"
#include "server/stream_server.h"
#include "server/view_plan.h"
#include "server/session.h"
#include "tests/support/pool_gate.h"
#include "tests/support/program_run.h"
#include "tests/support/stream_fixture.h"
#include "tests/support/test_certificates.h"

using namespace fwvr;
using namespace std::chrono_literals;
using fwvr::testing::fit_view;
using fwvr::testing::TestServer;

namespace {

// Raw int16 bands (the pool hook's "band" stage is theirs; v3 clients
// default to the coded stream).
ViewParams view(Vec3 d, int size, int levels) { return fit_view(d, size, levels, "haar", "raw"); }

void check_still_serving(const TestServer& s) {
  StreamClient ok(s.client());
  ok.connect();
  ok.open_dataset("phantom");
  CHECK(ok.render(view({0, 1, 0}, 32, 2)).stages.size() == 3);
}

// A plain socket speaking frames, for what StreamClient does not do
// (half-close, frames it would never send).
struct RawClient {
  boost::asio::io_context io;
  boost::asio::ip::tcp::socket socket{io};
  // `source`: a local address of the loopback range to connect from.
  explicit RawClient(uint16_t port, const std::string& source = {}) {
    if (!source.empty()) {
      socket.open(boost::asio::ip::tcp::v4());
      socket.bind({boost::asio::ip::make_address(source), 0});
    }
    socket.connect({boost::asio::ip::make_address("127.0.0.1"), port});
  }
  void send(const v1::ClientMessage& m) {
    boost::asio::write(socket, boost::asio::buffer(encode_frame(m, kMaxClientFrameBytes)));
  }
  void send_bytes(const std::string& bytes) { boost::asio::write(socket, boost::asio::buffer(bytes)); }
  // Every message until one for which `stop` is true (included) or, with no
  // `stop`, until the server closes (bounded by the server's own timeouts:
  // each test sets them short). Bytes read past `stop`'s message stay in
  // `decoder` for the next call.
  std::vector<v1::ServerMessage> read_until(const std::function<bool(const v1::ServerMessage&)>& stop) {
    std::vector<v1::ServerMessage> out;
    char buf[65536];
    for (;;) {
      v1::ServerMessage m;
      while (decoder.next(m)) {
        out.push_back(m);
        if (stop && stop(m)) return out;
      }
      boost::system::error_code ec;
      const size_t n = socket.read_some(boost::asio::buffer(buf), ec);
      if (n) decoder.feed(buf, n);
      if (ec) break;
    }
    for (v1::ServerMessage m; decoder.next(m);) out.push_back(m);
    return out;
  }
  std::vector<v1::ServerMessage> read_to_eof() { return read_until({}); }
  FrameDecoder decoder{kDefaultMaxServerFrameBytes};
};

v1::ClientMessage hello_message() {
  v1::ClientMessage m;
  m.mutable_hello()->set_max_version(kProtocolVersion);
  m.mutable_hello()->set_min_version(kMinProtocolVersion);
  return m;
}

// The hello, then OpenDataset "phantom", on a raw connection.
void open_phantom(RawClient& r) {
  r.send(hello_message());
  v1::ClientMessage open;
  open.mutable_open_dataset()->set_name("phantom");
  r.send(open);
}

using fwvr::testing::Gate;
using fwvr::testing::OpenAtExit;

// The stats of the newest open session (the client the test connected last).
std::optional<SessionStats> newest_session(const TestServer& s) {
  std::optional<SessionStats> newest;
  for (const auto& st : s.server->session_stats()) {
    if (st.open && (!newest || st.id > newest->id)) newest = st;
  }
  return newest;
}

// Waits (at most 10 s) until the newest session has read its client's
// half-close: what the reader saw before that (a cancel) is handled too,
// since it handles messages in order.
void wait_read_closed(const TestServer& s) {
  for (int i = 0; i < 1000; ++i) {
    const auto st = newest_session(s);
    if (st && st->read_closed) return;
    std::this_thread::sleep_for(10ms);
  }
  FAIL("the server did not read the half-close within 10 s");
}

// Fills the send queue of the newest session (whose client does not read) with
// UNKNOWN_DATASET replies until `target` <= cap - queued < target + 30 (the
// smallest reply is ~30 bytes; each name byte adds one to the reply).
// False when the session ended meanwhile (a reply did not fit: the settled
// state was stale).
bool fill_queue(TestServer& s, StreamClient& c, size_t cap, size_t target) {
  const auto open_unknown = [&](size_t n) {
    v1::ClientMessage m;
    m.mutable_open_dataset()->set_name(std::string(n, 'x'));
    c.send(m);
  };
  const auto settle = [&](uint64_t expected) {
    // Wait until the replies are all queued or written and the writer is
    // blocked (nothing moves for 200 ms).
    std::optional<SessionStats> last = SessionStats{};
    int still = 0;
    for (int i = 0; i < 2000 && still < 20; ++i) {
      std::this_thread::sleep_for(10ms);
      const auto now = newest_session(s);
      if (!now) return std::optional<SessionStats>();
      const SessionStats st = *now;
      const bool all = st.queued_bytes + st.bytes_written >= expected;
      still = all && st.queued_bytes == last->queued_bytes && st.bytes_written == last->bytes_written ? still + 1 : 0;
      last = st;
    }
    return last;
  };
  auto settled = settle(0);
  if (!settled) return false;
  SessionStats st = *settled;
  uint64_t total = st.queued_bytes + st.bytes_written;
  open_unknown(64);
  if (!(settled = settle(total + 1))) return false;
  st = *settled;
  const size_t d64 = st.queued_bytes + st.bytes_written - total;  // frame of a 64-byte name
  REQUIRE(d64 > 64);
  total += d64;
  const size_t base = d64 - 64;
  for (int rounds = 0; rounds < 100000; ++rounds) {
    REQUIRE(st.queued_bytes <= cap);
    const size_t remaining = cap - st.queued_bytes;
    REQUIRE(remaining >= target);
    const size_t excess = remaining - target;
    if (excess < base + 1) return true;
    const size_t n = excess >= d64 ? 64 : excess - base;
    const size_t count = std::max<size_t>(1, excess / d64 / 4);  // big steps while far away
    for (size_t k = 0; k < (n == 64 ? count : 1); ++k) {
      open_unknown(n);
      total += base + n;
    }
    if (!(settled = settle(total))) return false;
    st = *settled;
  }
  FAIL("queue never filled");
  return false;
}

// What the non-reading client finally sees once it reads everything.
enum class Outcome { kSlowConsumer, kRoomLeft, kOther };

// The bytes of the frames a raw view's band `index` is queued as (whole
// bands when chunk_bytes is 0), computed as the session does.
size_t band_frames_bytes(const ViewParams& p, uint64_t request_id, size_t index, size_t chunk_bytes, size_t cap,
                         size_t* band_count = nullptr) {
  const Dataset& d = *fwvr::testing::phantom_registry()->find("phantom");
  const ViewPlan plan = plan_view(make_view_request(p, request_id), d, 0, {});
  if (band_count) *band_count = plan.bands.size();
  const ViewComputation vc = compute_view(plan, 1);
  const BandSlot slot = plan.bands.at(index);
  const QuantisedBand q = quantise_band(band_of(vc.bands, slot), slot.level, slot.kind);
  size_t bytes = 0;
  for (v1::Band& chunk : band_to_chunks(q, request_id, static_cast<uint32_t>(index), chunk_bytes)) {
    v1::ServerMessage m;
    *m.mutable_band() = std::move(chunk);
    bytes += encode_frame(m, cap).size();
  }
  return bytes;
}

// The send queue is filled to within 30 bytes of its cap, then a view's pool
// task fails (its error reply does not fit) or its last band leaves no room
// for the ViewDone. Deterministic whatever the load: the writer is stuck in
// the middle of one 526 KB frame (the plug: a first view's only band, whole,
// as the server sends bands with chunk_bytes 0), far more than the two ends'
// socket buffers take while the client does not read (SO_SNDBUF and
// SO_RCVBUF 4096, doubled by the kernel, plus one send buffer of up to 64 KB
// on loopback). A frame counts against the queue until its last byte is
// written, so nothing the kernel does later makes room. Before, with small
// frames only, the writer could be stuck a few bytes before the end of one,
// which the kernel took later (a receive queue collapsed under memory
// pressure): the reply fitted, and under load all six tries could (1 run in
// 6 at load 9); a 33 KB plug was still taken whole now and then.
Outcome run_full_queue_case(const std::string& stage) {
  const size_t cap = size_t{1} << 20;
  // An error reply far longer than the 30 bytes left.
  const std::string long_failure(30000, 'f');
  constexpr uint64_t kPlug = 1, kView = 2;  // the sleeper's request ids
  Gate gate;
  std::atomic<int> bands{0};
  std::atomic<bool> armed{true};  // the sleeper's view only, not the check's
  StreamServerOptions o;
  o.queue_cap_bytes = cap;
  o.socket_send_buffer = 4096;
  o.chunk_bytes = 0;  // whole bands: the plug is one frame
  // 32^2, J = 1: four bands; the hook holds the task named by `stage`.
  o.pool_hook = [&](const char* what, uint64_t id) {
    if (id != kView || !armed) return;
    const std::string w = what;
    if (stage == "compute" && w == "compute") {
      gate.wait_here();
      throw Error(long_failure);
    }
    if (stage == "band" && w == "band" && ++bands == 1) {
      gate.wait_here();
      throw Error(long_failure);
    }
    if (stage == "finish" && w == "band" && ++bands == 4) gate.wait_here();
  };
  TestServer s(o);
  OpenAtExit open_at_exit{gate};
  StreamClient sleeper(s.sleeper_client());
  sleeper.connect();
  sleeper.open_dataset("phantom");

  // The plug: 1024^2, J = 1, interacting: the approximation band alone,
  // 512 x 257 complex int16 = 526,336 payload bytes in one frame.
  ViewParams plug = view({0, 1, 0}, 1024, 1);
  plug.interacting = true;
  size_t plug_bands = 0;
  const size_t plug_bytes = band_frames_bytes(plug, kPlug, 0, 0, cap, &plug_bands);
  REQUIRE(plug_bands == 1);
  REQUIRE(plug_bytes > 526336);
  REQUIRE(sleeper.request_view(plug) == kPlug);
  // Until the writer is stuck in it: the frame still queued, nothing moving.
  {
    std::optional<SessionStats> last;
    int still = 0;
    for (int i = 0; i < 2000 && still < 20; ++i) {
      std::this_thread::sleep_for(10ms);
      const auto now = newest_session(s);
      REQUIRE(now);
      const bool in = now->queued_bytes >= plug_bytes;
      still = in && last && now->queued_bytes == last->queued_bytes && now->bytes_written == last->bytes_written
                  ? still + 1
                  : 0;
      last = now;
    }
    REQUIRE(still >= 20);  // the socket buffers took all of the plug: they are larger than this test assumes
  }

  const ViewParams p = view({1, 0.3, 0.1}, 32, 1);
  REQUIRE(sleeper.request_view(p) == kView);
  REQUIRE(gate.wait_entered());
  // Leave room for the last band (its frames, computed here the same way),
  // but not for the ViewDone that follows it (> 30 bytes).
  size_t target = 0;
  if (stage == "finish") {
    size_t count = 0;
    target = band_frames_bytes(p, kView, 3, o.chunk_bytes, cap, &count);
    REQUIRE(count == 4);
  }
  const bool filled = fill_queue(s, sleeper, cap, target);
  const std::optional<SessionStats> at_fill = newest_session(s);
  gate.release();
  REQUIRE(filled);  // the session ended while the queue was filled
  // Not a byte is read before the server has decided: reading lets the
  // writer finish the plug, and the room that makes would be found by a
  // decision still waiting for the strand under load (failed 1 in 5 runs at
  // load 9). The released task's handler either queues the reply or clears
  // the queue for the goodbye, in one strand handler that the writer cannot
  // interleave with: the first change of the queue is the decision.
  for (int i = 0; i < 1000; ++i) {  // 10 s
    const auto now = newest_session(s);
    if (!now || now->queued_bytes != at_fill->queued_bytes) break;
    std::this_thread::sleep_for(10ms);
  }
  Outcome outcome = Outcome::kOther;
  std::ostringstream seen;  // what the client read, for a failure's message
  size_t unknown = 0, plug_bytes_read = 0;
  const auto until = std::chrono::steady_clock::now() + 10s;
  while (outcome == Outcome::kOther && std::chrono::steady_clock::now() < until) {
    std::optional<v1::ServerMessage> m;
    size_t frame = 0;
    try {
      m = sleeper.read_message(100ms, &frame);
    } catch (const Error&) {
      break;  // closed without a goodbye
    }
    if (!m) continue;
    if (m->has_error() && m->error().code() == v1::ERROR_UNKNOWN_DATASET) {
      ++unknown;
    } else {
      if (m->has_band() && m->band().request_id() == kPlug) plug_bytes_read += frame;
      seen << " [" << m->body_case() << (m->has_error() ? " " + v1::ErrorCode_Name(m->error().code()) : "")
           << (m->has_band() ? " request " + std::to_string(m->band().request_id()) : "") << ", " << frame
           << " B, after " << unknown << " UNKNOWN_DATASET]";
    }
    if (m->has_error() && m->error().fatal()) {
      outcome = m->error().code() == v1::ERROR_SLOW_CONSUMER ? Outcome::kSlowConsumer : Outcome::kOther;
      break;
    }
    // Room was left after all: the failure or the ViewDone was queued.
    if (m->has_error() && m->error().code() == v1::ERROR_INTERNAL) outcome = Outcome::kRoomLeft;
    if (m->has_view_done() && m->view_done().request_id() == kView) outcome = Outcome::kRoomLeft;
  }
  if (outcome != Outcome::kSlowConsumer && at_fill) {
    UNSCOPED_INFO("after the fill: queued " << at_fill->queued_bytes << " of " << cap << ", written "
                                            << at_fill->bytes_written << ", plug " << plug_bytes << " B; read:"
                                            << seen.str());
  }
  armed = false;
  check_still_serving(s);
  return outcome;
}

// Sends view `p` on `c` and reads until its answer: true when the server
// refused it for its memory budget (checked to be that refusal), false when
// it was served.
bool refused_for_memory(StreamClient& c, const ViewParams& p) {
  const uint64_t id = c.request_view(p);
  for (int k = 0; k < 600; ++k) {  // 60 s: a 1024^2 view under ASan
    auto m = c.read_message(100ms);
    if (!m) continue;
    if (m->has_error() && m->error().request_id() == id) {
      CHECK_FALSE(m->error().fatal());
      CHECK(v1::ErrorCode_Name(m->error().code()) == "ERROR_RATE_LIMITED");
      CHECK(std::string(m->error().message()).find("memory budget") != std::string::npos);
      return true;
    }
    if (m->has_view_done() && m->view_done().request_id() == id) return false;
  }
  FAIL("neither an error nor the view");
  return false;
}

// The server's memory in use once it is `bytes` (or after 10 s).
size_t wait_memory_in_use(const TestServer& s, size_t bytes) {
  for (int i = 0; i < 1000 && s.server->memory_in_use() != bytes; ++i) std::this_thread::sleep_for(10ms);
  return s.server->memory_in_use();
}

}  // namespace

TEST_CASE("no exception leaves a handler: a full send queue when a pool task fails or a view finishes",
          "[stream][hardening]") {
  for (const std::string stage : {"compute", "band", "finish"}) {
    DYNAMIC_SECTION(stage) {
      // Once: the queue's state does not depend on the kernel (run_full_queue_case).
      CHECK(run_full_queue_case(stage) == Outcome::kSlowConsumer);
    }
  }
}

TEST_CASE("a failing pool task with room in the queue: an error for that view, the session goes on",
          "[stream][hardening]") {
  for (const std::string stage : {"compute", "band"}) {
    DYNAMIC_SECTION(stage) {
      std::atomic<bool> once{true};
      StreamServerOptions o;
      o.pool_hook = [&](const char* what, uint64_t) {
        if (stage == what && once.exchange(false)) throw 42;  // not even a std::exception
      };
      TestServer s(o);
      StreamClient c(s.client());
      c.connect();
      c.open_dataset("phantom");
      const uint64_t id = c.request_view(view({1, 0, 0}, 32, 1));
      std::optional<v1::ErrorReply> e;
      for (int i = 0; i < 100 && !e; ++i) {
        auto m = c.read_message(100ms);
        if (m && m->has_error()) e = m->error();
      }
      REQUIRE(e);
      CHECK(v1::ErrorCode_Name(e->code()) == "ERROR_INTERNAL");
      CHECK(e->request_id() == id);
      CHECK_FALSE(e->fatal());
      CHECK(c.render(view({0, 0, 1}, 32, 1)).stages.size() == 2);
      check_still_serving(s);
    }
  }
}

TEST_CASE("directions and up vectors of any finite magnitude give the unit vector's view", "[stream][hardening]") {
  TestServer s;
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  const ViewSummary ref = c.render(view({1, 0.5, 0.25}, 32, 1));
  for (double scale : {1e300, 1e155, 1e-300}) {
    INFO("scale " << scale);
    ViewParams p = view({scale, scale / 2, scale / 4}, 32, 1);
    p.up = {0, 0, scale};
    const ViewSummary v = c.render(p);
    const auto& h = v.header;
    for (const v1::Vec3& w : {h.d(), h.u(), h.v()}) {
      CHECK(std::isfinite(w.x()));
      CHECK(std::isfinite(w.y()));
      CHECK(std::isfinite(w.z()));
    }
    CHECK(std::abs(h.d().x() - ref.header.d().x()) < 1e-12);
    REQUIRE(v.final_image.pixels.size() == ref.final_image.pixels.size());
    double diff = 0;
    for (size_t i = 0; i < v.final_image.pixels.size(); ++i) {
      diff = std::max(diff, static_cast<double>(std::abs(v.final_image.pixels[i] - ref.final_image.pixels[i])));
    }
    CHECK(diff == 0);  // the same basis to the last bit or close: the same quantised bands
  }
}

TEST_CASE("a client that half-closes after its request gets the whole stream", "[stream][hardening]") {
  StreamServerOptions o;
  o.idle_timeout_s = 5;  // bounds read_to_eof should the server never close
  TestServer s(o);
  RawClient r(s.server->port());
  open_phantom(r);
  v1::ClientMessage request;
  *request.mutable_view_request() = make_view_request(view({1, 0.2, 0}, 64, 2), 1);
  r.send(request);
  r.socket.shutdown(boost::asio::ip::tcp::socket::shutdown_send);
  const auto messages = r.read_to_eof();
  int bands = 0;
  bool header = false, done = false;
  for (const auto& m : messages) {
    CHECK_FALSE(m.has_error());
    header = header || m.has_view_header();
    if (m.has_band()) ++bands;
    if (m.has_view_done()) {
      done = true;
      CHECK_FALSE(m.view_done().cancelled());
      CHECK(m.view_done().bands_sent() == 7);
    }
  }
  CHECK(header);
  CHECK(bands >= 7);  // 7 bands, some in several chunks
  CHECK(done);
  check_still_serving(s);
}

// Found by tests/fuzz session (seed supersede_cancel): the pool task of a
// cancelled view returned without waking the writer, so a client that had
// half-closed held its session until the idle timeout.
TEST_CASE("a client that cancels a view still computing and half-closes is closed at once", "[stream][hardening]") {
  Gate gate;
  StreamServerOptions o;
  o.idle_timeout_s = 3;  // before the fix the session ended here, with ERROR_TIMEOUT
  o.pool_hook = [&](const char* what, uint64_t) {
    if (std::string(what) == "compute") gate.wait_here();
  };
  TestServer s(o);
  OpenAtExit open_at_exit{gate};
  for (const char* coding : {"embedded", "raw"}) {
    INFO(coding);
    gate.reset();
    RawClient r(s.server->port());
    open_phantom(r);
    ViewParams p = view({1, 0.2, 0}, 32, 2);
    p.coding = coding;
    v1::ClientMessage request;
    *request.mutable_view_request() = make_view_request(p, 1);
    r.send(request);
    REQUIRE(gate.wait_entered());  // the view is on the pool
    v1::ClientMessage cancel;
    cancel.mutable_cancel()->set_request_id(1);
    r.send(cancel);
    r.socket.shutdown(boost::asio::ip::tcp::socket::shutdown_send);
    // The case of the bug: the cancel and the half-close are read while the
    // task is held, so only the task's end can close the session.
    wait_read_closed(s);
    gate.release();
    bool cancelled = false;
    for (const auto& m : r.read_to_eof()) {
      if (m.has_error()) FAIL_CHECK(m.error().message());
      if (m.has_view_done()) cancelled = m.view_done().cancelled();
    }
    CHECK(cancelled);
  }
  gate.release();
  check_still_serving(s);
}

// Found by tests/fuzz session (a session alive 20 s after its input ended;
// input kept as tests/fuzz/corpus/session/coded_supersede_while_computing):
// when a coded view superseded one whose stream was still being computed,
// the old task's completion returned without starting the new view (it had
// waited for that task), so the new view never came, and a client that had
// half-closed held its session until the idle timeout. The list reply
// shows the second request was handled while the first task was held.
TEST_CASE("a coded view that supersedes one still computing is streamed, half-closed or not", "[stream][hardening]") {
  Gate gate;
  StreamServerOptions o;
  o.idle_timeout_s = 3;  // before the fix the session ended here, with ERROR_TIMEOUT and no second view
  o.pool_hook = [&](const char* what, uint64_t) {
    if (std::string(what) == "compute") gate.wait_here();
  };
  TestServer s(o);
  OpenAtExit open_at_exit{gate};
  for (const bool half_close : {true, false}) {
    INFO("half-closed: " << half_close);
    gate.reset();
    RawClient r(s.server->port());
    open_phantom(r);
    ViewParams first = view({1, 0.3, 0.2}, 32, 2);
    first.coding = "embedded";
    first.interacting = true;
    ViewParams second = view({1, 0.2, 0}, 32, 2);
    second.coding = "embedded";
    v1::ClientMessage request;
    *request.mutable_view_request() = make_view_request(first, 1);
    r.send(request);
    REQUIRE(gate.wait_entered());  // the first view is on the pool
    *request.mutable_view_request() = make_view_request(second, 2);
    r.send(request);
    v1::ClientMessage list;
    list.mutable_list_datasets();
    r.send(list);
    // Replies in order: hello, dataset info, then the list, after the second request was handled.
    bool listed = false;
    for (const auto& m : r.read_until([](const v1::ServerMessage& x) { return x.has_dataset_list(); })) {
      REQUIRE_FALSE(m.has_error());
      listed = listed || m.has_dataset_list();
    }
    REQUIRE(listed);
    if (half_close) r.socket.shutdown(boost::asio::ip::tcp::socket::shutdown_send);
    gate.release();
    int done = 0;
    bool second_streamed = false;
    // Half-closed: the server closes once the second view is written. Open:
    // the idle timeout closes it 3 s after the last byte written.
    for (const auto& m : r.read_to_eof()) {
      if (m.has_error()) {
        CHECK(!half_close);
        CHECK(v1::ErrorCode_Name(m.error().code()) == "ERROR_TIMEOUT");
        CHECK(done == 1);  // the timeout only after the second view
      }
      if (m.has_view_done()) {
        ++done;
        CHECK(m.view_done().request_id() == 2);
        CHECK_FALSE(m.view_done().cancelled());
        second_streamed = m.view_done().packets_sent() > 0;
      }
    }
    CHECK(done == 1);
    CHECK(second_streamed);
  }
  gate.release();
  check_still_serving(s);
}

// Found by tests/fuzz session (ASan: double free): a cancel while a pool
// task worked on the view made finish_view drop job.result under the task
// (computing into it, or encoding a band from it). Here the cancel arrives
// while the first band's task waits at the hook, just before it reads
// job.result; before the fix the ASan pass of scripts/test.sh reports a
// heap-use-after-free in that task.
TEST_CASE("a cancel while a band is being encoded leaves the task its result", "[stream][hardening]") {
  Gate gate;
  StreamServerOptions o;
  o.pool_hook = [&](const char* what, uint64_t) {
    if (std::string(what) == "band") gate.wait_here();
  };
  TestServer s(o);
  OpenAtExit open_at_exit{gate};
  RawClient r(s.server->port());
  open_phantom(r);
  v1::ClientMessage request;
  *request.mutable_view_request() = make_view_request(view({1, 0.2, 0}, 32, 2), 1);
  r.send(request);
  REQUIRE(gate.wait_entered());
  v1::ClientMessage cancel;
  cancel.mutable_cancel()->set_request_id(1);
  r.send(cancel);
  // The cancel is handled while the task waits: its ViewDone comes before
  // the task may go on.
  bool cancelled = false;
  for (const auto& m : r.read_until([](const v1::ServerMessage& x) { return x.has_view_done(); })) {
    if (m.has_error()) FAIL_CHECK(m.error().message());
    if (m.has_view_done()) cancelled = m.view_done().cancelled();
  }
  CHECK(cancelled);
  gate.release();
  r.socket.shutdown(boost::asio::ip::tcp::socket::shutdown_send);
  for (const auto& m : r.read_to_eof()) {
    if (m.has_error()) FAIL_CHECK(m.error().message());
    CHECK_FALSE(m.has_view_done());  // answered once
  }
  check_still_serving(s);
}

TEST_CASE("cancel of a finished view, an empty frame before hello", "[stream][hardening][invalid]") {
  TestServer s;
  SECTION("cancel of a finished view answers UNKNOWN_REQUEST, a second cancel too") {
    StreamClient c(s.client());
    c.connect();
    c.open_dataset("phantom");
    const ViewSummary v = c.render(view({1, 0, 0}, 32, 1));
    for (int i = 0; i < 2; ++i) {
      v1::ClientMessage m;
      m.mutable_cancel()->set_request_id(v.header.request_id());
      c.send(m);
      std::optional<v1::ServerMessage> reply;
      for (int k = 0; k < 100 && !reply; ++k) reply = c.read_message(100ms);
      REQUIRE(reply);
      REQUIRE(reply->has_error());
      CHECK(v1::ErrorCode_Name(reply->error().code()) == "ERROR_UNKNOWN_REQUEST");
      CHECK_FALSE(reply->error().fatal());
    }
    // A running view's cancel is answered once with ViewDone(cancelled), then UNKNOWN_REQUEST.
    const uint64_t id = c.request_view(view({0, 1, 0}, 512, 3));
    for (int i = 0; i < 2; ++i) {
      v1::ClientMessage m;
      m.mutable_cancel()->set_request_id(id);
      c.send(m);
    }
    bool cancelled = false, unknown = false;
    for (int k = 0; k < 200 && !(cancelled && unknown); ++k) {
      auto reply = c.read_message(100ms);
      if (!reply) continue;
      if (reply->has_view_done()) {
        CHECK_FALSE(cancelled);  // only once
        cancelled = reply->view_done().cancelled();
      }
      if (reply->has_error()) {
        CHECK(v1::ErrorCode_Name(reply->error().code()) == "ERROR_UNKNOWN_REQUEST");
        unknown = true;
      }
    }
    CHECK(cancelled);
    CHECK(unknown);
    CHECK(c.render(view({0, 0, 1}, 32, 1)).stages.size() == 2);
  }
  SECTION("an empty frame before hello is BAD_FRAME") {
    RawClient r(s.server->port());
    r.send_bytes(std::string(1, '\0'));  // length prefix 0: an empty message
    const auto messages = r.read_to_eof();
    REQUIRE(messages.size() == 1);
    REQUIRE(messages[0].has_error());
    CHECK(v1::ErrorCode_Name(messages[0].error().code()) == "ERROR_BAD_FRAME");
    CHECK(messages[0].error().fatal());
  }
  check_still_serving(s);
}

TEST_CASE("bind takes a host name", "[stream][hardening]") {
  StreamServerOptions o;
  o.bind = "localhost";
  TestServer s(o);
  const std::string a = s.server->address();
  CHECK((a.rfind("127.0.0.1:", 0) == 0 || a.rfind("[::1]:", 0) == 0));
  if (a.rfind("127.0.0.1:", 0) == 0) check_still_serving(s);
  o.bind = "no-such-host.invalid";
  CHECK_THROWS_AS(TestServer(o), Error);
}

TEST_CASE("slots cannot be held: first-view deadline, per-address cap, refused connections not counted",
          "[stream][hardening]") {
  SECTION("hello and then lists only: TIMEOUT at the first-view deadline, though never idle") {
    StreamServerOptions o;
    o.first_view_timeout_s = 0.5;
    TestServer s(o);
    StreamClient c(s.client());
    c.connect();
    std::optional<v1::ErrorReply> e;
    const auto until = std::chrono::steady_clock::now() + 10s;
    while (!e && std::chrono::steady_clock::now() < until) {
      v1::ClientMessage m;
      m.mutable_list_datasets();
      c.send(m);  // activity: renews the idle timeout, not the first-view deadline
      try {
        auto r = c.read_message(100ms);
        if (r && r->has_error()) e = r->error();
      } catch (const Error&) {
        break;
      }
      std::this_thread::sleep_for(20ms);
    }
    REQUIRE(e);
    CHECK(v1::ErrorCode_Name(e->code()) == "ERROR_TIMEOUT");
    CHECK(e->fatal());
    CHECK(std::string(e->message()).find("first-view") != std::string::npos);
    check_still_serving(s);
  }
  SECTION("per-address cap: the third session from 127.0.0.1 is refused, 127.0.0.2 is served") {
    StreamServerOptions o;
    o.max_sessions_per_address = 2;
    TestServer s(o);
    StreamClient a(s.client()), b(s.client()), c(s.client());
    a.connect();
    b.connect();
    try {
      c.connect();
      FAIL("a third session from one address was accepted");
    } catch (const ProtocolError& e) {
      CHECK(v1::ErrorCode_Name(e.code()) == "ERROR_SERVER_BUSY");
      CHECK(std::string(e.what()).find("this address") != std::string::npos);
    }
    RawClient other(s.server->port(), "127.0.0.2");
    other.send(hello_message());
    v1::ClientMessage list;
    list.mutable_list_datasets();
    other.send(list);
    other.socket.shutdown(boost::asio::ip::tcp::socket::shutdown_send);
    const auto messages = other.read_to_eof();
    REQUIRE(messages.size() == 2);
    CHECK(messages[0].has_hello());
    CHECK(messages[1].has_dataset_list());
  }
  SECTION("refused connections do not hold slots: a flood of them, then a real client") {
    StreamServerOptions o;
    o.max_sessions = 2;
    o.max_sessions_per_address = 0;
    TestServer s(o);
    auto a = std::make_unique<StreamClient>(s.client());
    StreamClient b(s.client());
    a->connect();
    b.connect();
    // 20 refused clients that stay connected (so their sessions linger
    // until the 2 s goodbye deadline).
    std::vector<std::unique_ptr<RawClient>> flood;
    for (int i = 0; i < 20; ++i) {
      flood.push_back(std::make_unique<RawClient>(s.server->port()));
      flood.back()->send(hello_message());
    }
    // Every one of them is answered SERVER_BUSY.
    for (auto& f : flood) {
      FrameDecoder decoder(kDefaultMaxServerFrameBytes);
      char buf[4096];
      v1::ServerMessage m;
      bool got = false;
      while (!got) {
        boost::system::error_code ec;
        const size_t n = f->socket.read_some(boost::asio::buffer(buf), ec);
        if (n) decoder.feed(buf, n);
        got = decoder.next(m);
        if (ec) break;
      }
      REQUIRE(got);
      CHECK(v1::ErrorCode_Name(m.error().code()) == "ERROR_SERVER_BUSY");
    }
    a->close();
    a.reset();
    // Wait (bounded) until the server has seen that close: one slot free.
    for (int i = 0; i < 200; ++i) {
      size_t holding = 0;
      for (const auto& st : s.server->session_stats()) holding += st.open && !st.refused;
      if (holding < 2) break;
      std::this_thread::sleep_for(10ms);
    }
    StreamClient c(s.client());
    c.connect();  // the refused sessions are still open, but hold no slot
    c.open_dataset("phantom");
    CHECK(c.render(view({1, 0, 0}, 32, 1)).stages.size() == 2);
  }
}

// Deterministic whatever the load: every state the test checks is a
// condition it waits for (a lease held at the pool hook's gate, a frame the
// socket buffers cannot take), never a time. Before, a non-reading client's
// queue was filled with thousands of small replies, each batch waited for
// until nothing moved for 200 ms; under load that took longer than the
// 30-s first-view deadline, and the server closed the client while it was
// still sending (failed in 1 of 2 clean-clone runs).
TEST_CASE("memory budget: compute buffers and send queues of all sessions count, over it a view is refused",
          "[stream][hardening][memory]") {
  // `big` fills most of the budget: 1024^2, J = 1, interacting (raw: the
  // approximation band alone), compute buffers 3 x 1024 x 513 x 8 bytes =
  // 12.6 MB. The budget leaves 256 KiB beside it: less than a 256^2 view's
  // compute buffers (3 x 256 x 129 x 8 = 0.79 MB) or big's band in a queue
  // (one 526 KB frame).
  ViewParams big = view({1, 0, 0}, 1024, 1);
  big.interacting = true;
  const size_t big_compute = 3 * size_t{1024} * 513 * 8;
  Gate gate;
  std::atomic<bool> hold{false};  // the next compute task waits at the gate
  StreamServerOptions o;
  o.memory_budget_bytes = big_compute + (256 << 10);
  o.queue_cap_bytes = 4 << 20;  // a 2048^2 view's 1024^2 bands whole (2.1 MB) fit it: the budget refuses that view
  o.socket_send_buffer = 4096;
  o.chunk_bytes = 0;  // whole bands: big's band is one frame
  o.pool_hook = [&](const char* what, uint64_t) {
    if (std::string(what) == "compute" && hold.exchange(false)) gate.wait_here();
  };
  TestServer s(o);
  OpenAtExit open_at_exit{gate};
  const auto wait_in_use = [&](size_t bytes) { return wait_memory_in_use(s, bytes); };
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  // Compute buffers alone: 2048^2 needs 3 x 2048 x 1025 x 8 = 50 MB.
  CHECK(refused_for_memory(c, view({1, 0, 0}, 2048, 1)));
  CHECK_FALSE(refused_for_memory(c, big));

  {  // another session's view while it computes
    StreamClient other(s.client());
    other.connect();
    other.open_dataset("phantom");
    hold = true;
    auto rendered = std::async(std::launch::async, [&] { return other.render(view({0, 1, 0}, 256, 3)); });
    REQUIRE(gate.wait_entered());  // its lease is held
    CHECK(s.server->memory_in_use() >= 3 * size_t{256} * 129 * 8);
    CHECK(refused_for_memory(c, big));
    gate.release();
    CHECK(rendered.get().stages.size() == 4);
  }
  {  // another session's send queue
    // A client that does not read: big's band, one frame the socket buffers
    // cannot take (SO_SNDBUF and SO_RCVBUF 4096, doubled by the kernel),
    // stays queued, counted until its last byte is written.
    auto sleeper = std::make_unique<StreamClient>(s.sleeper_client());
    sleeper->connect();
    sleeper->open_dataset("phantom");
    size_t bands = 0;
    const size_t band_bytes = band_frames_bytes(big, 1, 0, 0, o.queue_cap_bytes, &bands);
    REQUIRE(bands == 1);
    REQUIRE(sleeper->request_view(big) == 1);
    // Until its view is done (lease given back, ViewDone queued): then only its queue counts.
    std::optional<SessionStats> st;
    for (int i = 0; i < 6000; ++i) {  // 60 s
      st = newest_session(s);
      REQUIRE(st);
      if (st->queued_bytes >= band_bytes && s.server->memory_in_use() == st->queued_bytes) break;
      std::this_thread::sleep_for(10ms);
    }
    REQUIRE(st->queued_bytes >= band_bytes);
    REQUIRE(s.server->memory_in_use() == st->queued_bytes);
    CHECK(refused_for_memory(c, big));
    sleeper.reset();  // its queue goes with it
    CHECK(wait_in_use(0) == 0);
    CHECK_FALSE(refused_for_memory(c, big));
  }
  c.close();
  // Every lease and queue byte is given back.
  CHECK(wait_in_use(0) == 0);
}

// A TLS session holds its SSL stream's buffers for its whole life
// (kTlsSessionBytes, server/session.h), counted against the budget as
// queues and compute buffers are. The budget admits a 64^2 view beside
// three idle plaintext sessions but beside only two TLS ones: 2.5 sessions'
// buffers besides the view's compute buffers.
TEST_CASE("memory budget: TLS sessions' buffers count, a view that fits beside plaintext sessions is refused beside TLS ones",
          "[stream][hardening][memory][tls]") {
  REQUIRE(kTlsSessionBytes > 0);
  const auto certs =
      fwvr::testing::make_test_certificates(fwvr::testing::temp_path("fwvr_hardening_test", "certs"));
  const ViewParams p = view({1, 0, 0}, 64, 1);
  const size_t compute = 3 * size_t{64} * 33 * 8;  // 3 M (M/2 + 1) x 8 bytes, as the session estimates
  for (const bool tls : {false, true}) {
    INFO("TLS: " << tls);
    StreamServerOptions o;
    o.memory_budget_bytes = compute + 2 * kTlsSessionBytes + kTlsSessionBytes / 2;
    if (tls) {
      o.tls_cert_file = certs.server_cert;
      o.tls_key_file = certs.server_key;
    }
    TestServer s(o);
    std::vector<std::unique_ptr<StreamClient>> clients;
    for (int i = 0; i < 3; ++i) {
      StreamClientOptions c = s.client();
      c.tls.enabled = tls;
      c.tls.ca_file = certs.ca_cert;
      clients.push_back(std::make_unique<StreamClient>(c));
      clients.back()->connect();
      clients.back()->open_dataset("phantom");
    }
    const size_t per_session = tls ? kTlsSessionBytes : 0;
    CHECK(wait_memory_in_use(s, 3 * per_session) == 3 * per_session);  // idle: nothing else is held
    CHECK(refused_for_memory(*clients[0], p) == tls);
    clients.pop_back();
    CHECK(wait_memory_in_use(s, 2 * per_session) == 2 * per_session);
    CHECK_FALSE(refused_for_memory(*clients[0], p));
    clients.clear();
    CHECK(wait_memory_in_use(s, 0) == 0);
  }
}
