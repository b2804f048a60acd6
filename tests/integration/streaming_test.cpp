// End-to-end tests of the streaming system: an in-process StreamServer on
// 127.0.0.1 (ephemeral port) and StreamClient sessions. Every wait is bounded
// (client timeouts, deadlines in loops). The phantom is small (32^3) so the
// whole file runs in seconds.

#include <catch2/catch.hpp>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/write.hpp>

#include <atomic>
#include <cmath>
#include <mutex>
#include <thread>

#include "client/fourier_wavelet_reconstruction.h"
#include "client/stream_client.h"
#include "common/image_synthesis.h"
#include "server/phantom.h"
#include "common/wire.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/slice_extractor.h"
#include "server/stream_server.h"
#include "server/view_plan.h"
#include "tests/support/stream_fixture.h"

using namespace fwvr;
using namespace std::chrono_literals;
using fwvr::testing::direct_image;
using fwvr::testing::fit_view;
using fwvr::testing::TestServer;

namespace {

double max_abs(const Image& a) {
  double m = 0;
  for (float x : a.pixels) m = std::max(m, static_cast<double>(std::abs(x)));
  return m;
}

double max_diff(const Image& a, const Image& b) {
  REQUIRE(a.pixels.size() == b.pixels.size());
  double m = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) m = std::max(m, static_cast<double>(std::abs(a.pixels[i] - b.pixels[i])));
  return m;
}

// Quantisation tolerance: every component of a band is off by at most
// scale / 2 = peak / 65534 (common/quantised_band.h), ~1.5e-5 of that band's
// peak. The image is a sum of ~10 band contributions, each through filters of
// gain <= 2 per axis and level, so the total stays well below 1e-3 of the
// image's peak; a wrong band order or a missing band is off by > 1e-2.
constexpr double kQuantTolerance = 1e-3;

// The raw int16 bands (protocol v1/v2, CODING_RAW in v3): what this file
// tests; the coded stream is tested in coded_streaming_test.cpp.
ViewParams view(Vec3 d, int size, int levels, const std::string& wavelet = "haar") {
  return fit_view(d, size, levels, wavelet, "raw");
}

// Reads until an ErrorReply arrives (returned) or the server closes (nullopt).
std::optional<v1::ErrorReply> wait_error(StreamClient& c, std::chrono::milliseconds limit = 5s) {
  const auto until = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < until) {
    try {
      auto m = c.read_message(100ms);
      if (m && m->has_error()) return m->error();
    } catch (const Error&) {
      return std::nullopt;  // closed
    }
  }
  FAIL("neither an error reply nor a close within the time limit");
  return std::nullopt;
}

void check_still_serving(const TestServer& s) {
  StreamClient ok(s.client());
  ok.connect();
  ok.open_dataset("phantom");
  const ViewSummary v = ok.render(view({0, 1, 0}, 32, 2));
  CHECK(v.stages.size() == 3);
}

}  // namespace

TEST_CASE("approximation first, then details coarse to fine, stages match the direct path", "[stream]") {
  TestServer s;
  for (const std::string wavelet : {"haar", "cdf97"}) {
    StreamClient c(s.client());
    c.connect();
    CHECK(c.server_hello().version() == kProtocolVersion);
    const auto list = c.list_datasets();
    REQUIRE(list.size() == 1);
    CHECK(list[0].name() == "phantom");
    const v1::DatasetInfo info = c.open_dataset("phantom");
    CHECK(info.dims_size() == 3);
    CHECK(info.kernels(0) == "cubic");

    std::vector<Image> stage_images;
    const int M = 64, J = wavelet == "haar" ? 3 : 2;
    const ViewSummary v = c.render(view({1, 0.4, 0.2}, M, J, wavelet),
                                   [&](const StageEvent& e) { stage_images.push_back(*e.image); });
    const auto& h = v.header;
    REQUIRE(h.bands_size() == 1 + 3 * J);
    CHECK(h.bands(0).kind() == v1::BAND_APPROXIMATION);
    CHECK(h.bands(0).level() == static_cast<uint32_t>(J));
    for (int i = 1; i < h.bands_size(); ++i) {
      CHECK(h.bands(i).level() == static_cast<uint32_t>(J - (i - 1) / 3));
      CHECK(h.bands(i).kind() == static_cast<v1::BandKind>(1 + (i - 1) % 3));
      CHECK(h.bands(i).size() == static_cast<uint32_t>(M >> h.bands(i).level()));
    }
    REQUIRE(v.stages.size() == static_cast<size_t>(J + 1));
    for (int st = 0; st <= J; ++st) {
      CHECK(v.stages[st].stage == st);
      CHECK(v.stages[st].level == J + 1 - st);
      if (st > 0) CHECK(v.stages[st].bytes_received > v.stages[st - 1].bytes_received);
      // Stage st holds A_J and the details of levels J .. J - st + 1.
      const Image direct = direct_image(h, J + 1 - st);
      INFO(wavelet << " stage " << st);
      CHECK(max_diff(stage_images[st], direct) <= kQuantTolerance * max_abs(direct));
    }
    CHECK(v.stages.back().last);
    CHECK(v.done.bands_sent() == static_cast<uint32_t>(1 + 3 * J));
    CHECK_FALSE(v.done.cancelled());
    CHECK(v.done.bytes_sent() + frame_size(v1::ServerMessage().ByteSizeLong()) > 0);
    CHECK(v.bytes_received > v.done.bytes_sent());  // + the ViewDone frame itself
    CHECK(max_diff(v.final_image, direct_image(h)) <= kQuantTolerance * max_abs(direct_image(h)));
  }
  CHECK(s.log->count("info [session] view session=") >= 1);
}

TEST_CASE("interacting requests get the approximation only", "[stream]") {
  TestServer s;
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  ViewParams p = view({0.3, 1, 0}, 64, 3);
  p.interacting = true;
  const ViewSummary v = c.render(p);
  CHECK(v.header.bands_size() == 1);
  CHECK(v.header.finest_level() == 4);
  REQUIRE(v.stages.size() == 1);
  CHECK(v.stages[0].level == 4);
  CHECK(v.done.bands_sent() == 1);
  // Settling: the same view without the flag gets everything.
  p.interacting = false;
  CHECK(c.render(p).stages.size() == 4);
}

TEST_CASE("viewport rule: finest level sent is the smallest j with M < V 2^j", "[stream]") {
  CHECK(finest_level_for_viewport(256, 0) == 1);
  CHECK(finest_level_for_viewport(256, 256) == 1);
  CHECK(finest_level_for_viewport(256, 1000) == 1);
  CHECK(finest_level_for_viewport(256, 255) == 1);
  CHECK(finest_level_for_viewport(256, 127) == 2);
  CHECK(finest_level_for_viewport(256, 128) == 2);
  CHECK(finest_level_for_viewport(256, 100) == 2);
  CHECK(finest_level_for_viewport(256, 64) == 3);
  CHECK(finest_level_for_viewport(256, 32) == 4);
  CHECK(finest_level_for_viewport(256, 1) == 9);

  TestServer s;
  StreamClient c(s.client(30));  // a 30-pixel viewport
  c.connect();
  c.open_dataset("phantom");
  // M = 128: 128 < 30 * 2^j first at j = 3, so only A_3 (16^2) and D*_3 come.
  const ViewSummary v = c.render(view({1, 1, 1}, 128, 3));
  CHECK(v.header.finest_level() == 3);
  CHECK(v.header.bands_size() == 4);
  for (const auto& b : v.header.bands()) CHECK(b.level() >= 3);
  CHECK(v.done.bands_sent() == 4);
  CHECK(v.stages.size() == 2);
  // Per-view override of the viewport and the client's own finest level.
  ViewParams p = view({1, 1, 1}, 128, 3);
  p.viewport_width = 1024;
  p.finest_level = 2;
  const ViewSummary w = c.render(p);
  CHECK(w.header.finest_level() == 2);
  CHECK(w.header.bands_size() == 7);
  p.finest_level = 0;
  CHECK(c.render(p).header.bands_size() == 10);
}

TEST_CASE("a superseding request stops the old view's bands", "[stream]") {
  StreamServerOptions o;
  o.link.kbps = 4000;  // 64^2 x 3 levels ~ 33 kB: ~66 ms, long enough to supersede
  TestServer s(o);
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  const uint64_t first = c.request_view(view({1, 0, 0}, 128, 3));
  const uint64_t second = c.request_view(view({0, 1, 0}, 64, 2));
  int first_bands = 0;
  bool seen_second = false, done_second = false, first_after_second = false, first_done = false;
  const auto until = std::chrono::steady_clock::now() + 10s;
  while (!done_second && std::chrono::steady_clock::now() < until) {
    auto m = c.read_message(200ms);
    if (!m) continue;
    uint64_t id = 0;
    if (m->has_view_header()) id = m->view_header().request_id();
    if (m->has_band()) id = m->band().request_id();
    if (m->has_view_done()) id = m->view_done().request_id();
    if (id == second) seen_second = true;
    if (id == first) {
      if (m->has_band()) ++first_bands;
      if (m->has_view_done()) first_done = true;
      if (seen_second) first_after_second = true;
    }
    if (m->has_view_done() && id == second) done_second = true;
  }
  REQUIRE(done_second);
  CHECK_FALSE(first_after_second);
  CHECK_FALSE(first_done);
  CHECK(first_bands < 10);

  // Cancel: the current view ends with ViewDone(cancelled); an unknown id is an error.
  const uint64_t third = c.request_view(view({0, 0, 1}, 128, 3));
  c.cancel(third);
  bool cancelled = false;
  for (int i = 0; i < 50 && !cancelled; ++i) {
    auto m = c.read_message(200ms);
    if (m && m->has_view_done() && m->view_done().request_id() == third) cancelled = m->view_done().cancelled();
  }
  CHECK(cancelled);
  c.cancel(12345);
  auto e = wait_error(c);
  REQUIRE(e);
  CHECK(e->code() == v1::ERROR_UNKNOWN_REQUEST);
  CHECK(e->request_id() == 12345);
  CHECK_FALSE(e->fatal());
  CHECK(c.render(view({0, 1, 1}, 32, 1)).stages.size() == 2);  // the session goes on
}

TEST_CASE("16 clients with different directions at once, all correct", "[stream][concurrency]") {
  StreamServerOptions o;
  o.workers = 2;
  TestServer s(o);
  constexpr int kClients = 16;
  std::atomic<int> good{0};
  std::vector<std::string> failures(kClients);
  std::vector<std::thread> threads;
  for (int i = 0; i < kClients; ++i) {
    threads.emplace_back([&, i] {
      try {
        StreamClient c(s.client());
        c.connect();
        c.open_dataset("phantom");
        const double a = 2 * M_PI * i / kClients;
        for (int round = 0; round < 2; ++round) {
          const ViewSummary v = c.render(view({std::cos(a), std::sin(a), 0.3 * round - 0.1}, 64, 2));
          const Image direct = direct_image(v.header);
          if (v.stages.size() != 3 || max_diff(v.final_image, direct) > kQuantTolerance * max_abs(direct)) {
            failures[i] = "client " + std::to_string(i) + ": wrong image";
            return;
          }
        }
        ++good;
      } catch (const std::exception& e) {
        failures[i] = e.what();
      }
    });
  }
  for (auto& t : threads) t.join();
  for (const auto& f : failures) CHECK(f.empty());
  CHECK(good == kClients);
}

TEST_CASE("bad input gets an error or a clean close while others are served", "[stream][invalid]") {
  StreamServerOptions o;
  o.hello_timeout_s = 0.5;
  o.read_timeout_s = 0.5;
  TestServer s(o);
  StreamClient bystander(s.client());
  bystander.connect();
  bystander.open_dataset("phantom");

  const auto fresh = [&](bool hello = true) {
    auto c = std::make_unique<StreamClient>(s.client());
    c->connect(hello);
    return c;
  };
  const auto expect_code = [&](StreamClient& c, v1::ErrorCode code, bool fatal) {
    auto e = wait_error(c);
    REQUIRE(e);
    CHECK(v1::ErrorCode_Name(e->code()) == v1::ErrorCode_Name(code));
    CHECK(e->fatal() == fatal);
    if (fatal) {
      CHECK_FALSE(wait_error(c).has_value());  // then the server closes
    }
  };

  SECTION("garbage bytes before hello") {
    auto c = fresh(false);
    c->send_raw(std::string(64, '\xff'));
    expect_code(*c, v1::ERROR_FRAME_TOO_LARGE, true);
    auto d = fresh(false);
    d->send_raw(std::string("\x05\xff\xff\xff\xff\xff", 6));
    expect_code(*d, v1::ERROR_BAD_FRAME, true);
    auto h = fresh(false);
    h->send_raw("GET / HTTP/1.1\r\nHost: x\r\n\r\n");  // 'G' = 71-byte frame that never completes
    expect_code(*h, v1::ERROR_TIMEOUT, true);
  }
  SECTION("a truncated frame: timeout, or a clean close when the client gives up") {
    v1::ClientMessage m;
    m.mutable_hello()->set_max_version(1);
    const std::string frame = encode_frame(m, kMaxClientFrameBytes);
    auto c = fresh(false);
    c->send_raw(frame.substr(0, frame.size() - 1));
    expect_code(*c, v1::ERROR_TIMEOUT, true);
    auto d = fresh();
    d->open_dataset("phantom");
    v1::ClientMessage v;
    v.mutable_view_request()->set_request_id(1);
    const std::string vf = encode_frame(v, kMaxClientFrameBytes);
    d->send_raw(vf.substr(0, 3));
    d->close();  // disconnect in the middle of a frame
  }
  SECTION("an oversized length prefix after hello") {
    auto c = fresh();
    c->send_raw(std::string("\x80\x80\x80\x80\x04", 5));  // 2^30
    expect_code(*c, v1::ERROR_FRAME_TOO_LARGE, true);
  }
  SECTION("wrong protocol version, message before hello, hello twice, wrong token") {
    StreamClientOptions co = s.client();
    co.max_version = co.min_version = 99;
    StreamClient c(co);
    try {
      c.connect();
      FAIL("connect with version 99 succeeded");
    } catch (const ProtocolError& e) {
      CHECK(e.code() == v1::ERROR_UNSUPPORTED_VERSION);
    }
    auto d = fresh(false);
    v1::ClientMessage open;
    open.mutable_open_dataset()->set_name("phantom");
    d->send(open);
    expect_code(*d, v1::ERROR_PROTOCOL_STATE, true);
    auto e = fresh();
    v1::ClientMessage hello;
    hello.mutable_hello()->set_max_version(1);
    e->send(hello);
    expect_code(*e, v1::ERROR_PROTOCOL_STATE, true);
  }
  SECTION("unknown dataset, a path instead of a name (session goes on)") {
    auto c = fresh();
    for (const auto& [name, code] : std::vector<std::pair<std::string, v1::ErrorCode>>{
             {"nope", v1::ERROR_UNKNOWN_DATASET},
             {"../phantom", v1::ERROR_BAD_NAME},
             {"/etc/passwd", v1::ERROR_BAD_NAME},
             {"a/b", v1::ERROR_BAD_NAME},
             {std::string(65, 'a'), v1::ERROR_BAD_NAME}}) {
      v1::ClientMessage m;
      m.mutable_open_dataset()->set_name(name);
      c->send(m);
      expect_code(*c, code, false);
    }
    CHECK(c->open_dataset("phantom").name() == "phantom");
  }
  SECTION("bad view requests: zero/NaN direction, absurd size or levels, no dataset") {
    auto c = fresh();
    ViewParams p = view({0, 0, 1}, 32, 1);
    c->request_view(p);
    expect_code(*c, v1::ERROR_BAD_REQUEST, false);  // no dataset open yet
    c->open_dataset("phantom");
    std::vector<ViewParams> bad;
    bad.push_back(view({0, 0, 0}, 32, 1));
    bad.push_back(view({std::nan(""), 0, 1}, 32, 1));
    bad.push_back(view({1, 0, 0}, 1 << 30, 1));
    bad.push_back(view({1, 0, 0}, 33, 1));
    bad.push_back(view({1, 0, 0}, 32, 50));
    bad.push_back(view({1, 0, 0}, 32, 0));  // J = 0: the stream is always a decomposition
    bad.push_back(view({1, 0, 0}, 32, 5));  // 32 / 2^5 = 1: too deep for the size
    ViewParams k = view({1, 0, 0}, 32, 1);
    k.kernel = "kb6";  // the spectrum was built for cubic
    bad.push_back(k);
    ViewParams px = view({1, 0, 0}, 32, 1);
    px.fit = false;
    px.pixel = -1;
    bad.push_back(px);
    for (const ViewParams& b : bad) {
      const uint64_t id = c->request_view(b);
      auto e = wait_error(*c);
      REQUIRE(e);
      CHECK(e->code() == v1::ERROR_BAD_REQUEST);
      CHECK(e->request_id() == id);
      CHECK_FALSE(e->fatal());
    }
    CHECK(c->render(view({1, 0, 0}, 32, 1)).stages.size() == 2);
    // A wavelet ViewParams cannot name (it holds a Wavelet): the request as
    // a hostile client would put it on the wire.
    auto d = fresh();
    d->open_dataset("phantom");
    v1::ClientMessage m;
    *m.mutable_view_request() = make_view_request(view({1, 0, 0}, 32, 1), 1);
    m.mutable_view_request()->set_wavelet("db4");
    d->send(m);
    auto e = wait_error(*d);
    REQUIRE(e);
    CHECK(e->code() == v1::ERROR_BAD_REQUEST);
    CHECK(e->request_id() == 1);
    CHECK_FALSE(e->fatal());
  }
  SECTION("disconnect in the middle of a stream") {
    StreamClient c(s.client());
    c.connect();
    c.open_dataset("phantom");
    c.request_view(view({1, 0.5, 0}, 128, 3));
    (void)c.read_message(1s);
    c.close();
  }
  check_still_serving(s);
  CHECK(bystander.render(view({1, 0, 0}, 32, 1)).stages.size() == 2);
}

TEST_CASE("rate limit and token", "[stream][invalid]") {
  StreamServerOptions o;
  o.max_requests_per_second = 1;
  o.request_burst = 3;
  o.token = "s3cret";
  o.allow_plaintext_token = true;  // a token without TLS (tests/integration/tls_test.cpp: over TLS)
  TestServer s(o);
  StreamClient wrong(s.client());
  try {
    wrong.connect();
    FAIL("connect without the token succeeded");
  } catch (const ProtocolError& e) {
    CHECK(e.code() == v1::ERROR_UNAUTHORISED);
  }
  StreamClientOptions co = s.client();
  co.token = "s3cret";
  StreamClient c(co);
  c.connect();
  c.open_dataset("phantom");
  for (int i = 0; i < 6; ++i) c.request_view(view({1, 0, 0}, 32, 1));
  bool limited = false;
  for (int i = 0; i < 100 && !limited; ++i) {
    auto m = c.read_message(100ms);
    if (m && m->has_error()) limited = m->error().code() == v1::ERROR_RATE_LIMITED && !m->error().fatal();
  }
  CHECK(limited);
}

TEST_CASE("a client that never reads: the send queue stays under its cap", "[stream][memory]") {
  StreamServerOptions o;
  o.queue_cap_bytes = 64 * 1024;
  o.socket_send_buffer = 4096;
  o.max_image_size = 512;
  TestServer s(o);
  StreamClient sleeper(s.sleeper_client());
  sleeper.connect();
  sleeper.open_dataset("phantom");
  // 512^2, J = 3, down to level 2: A_3 + 3 x 64^2 + 3 x 128^2 bands, ~133 kB,
  // far more than the two small socket buffers and the 64 kB queue.
  ViewParams p = view({1, 0.2, 0.1}, 512, 3);
  p.finest_level = 2;
  sleeper.request_view(p);
  // A band of level 1 (256^2: 132 kB) cannot fit the queue at all: refused up front.
  std::this_thread::sleep_for(1s);
  const auto stats = s.server->session_stats();
  REQUIRE_FALSE(stats.empty());
  size_t peak = 0;
  uint64_t written = 0;
  for (const auto& st : stats) {
    CHECK(st.peak_queued_bytes <= o.queue_cap_bytes);
    peak = std::max(peak, st.peak_queued_bytes);
    written = std::max(written, st.bytes_written);
  }
  CHECK(peak > 16 * 1024);   // production really was held back by the cap ...
  CHECK(written < 133000);   // ... and the view could not complete
  check_still_serving(s);

  ViewParams too_big = view({1, 0, 0}, 512, 3);
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  c.request_view(too_big);
  auto e = wait_error(c);
  REQUIRE(e);
  CHECK(e->code() == v1::ERROR_BAD_REQUEST);
}

TEST_CASE("link shaping at 128 kbit/s delays the first stage by bytes / rate", "[stream][shaping]") {
  StreamServerOptions o;
  o.link.kbps = 128;
  TestServer s(o);
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  ViewParams p = view({1, 0, 0}, 128, 1);
  p.interacting = true;  // A_1 only: 64^2 half array, ~8.5 kB
  const ViewSummary v = c.render(p);
  REQUIRE(v.stages.size() == 1);
  const double bytes = static_cast<double>(v.stages[0].bytes_received);
  const double ideal_ms = (bytes - 1500) / (128000.0 / 8) * 1000;  // minus the bucket's initial burst
  INFO("bytes " << bytes << " ideal " << ideal_ms << " ms, got " << v.stages[0].ms_since_request);
  CHECK(bytes > 8000);
  CHECK(v.stages[0].ms_since_request >= 0.5 * ideal_ms);

  StreamServerOptions l;
  l.link.latency_ms = 150;
  TestServer slow(l);
  StreamClient d(slow.client());
  const auto t0 = std::chrono::steady_clock::now();
  d.connect();  // the ServerHello itself is delayed
  CHECK(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() >= 0.5 * 150);
}

TEST_CASE("the shaper delays requests too: a view's first frame comes one round trip after the request", "[stream][shaping]") {
  // Latency only (no rate): the request waits `latency` on the uplink before
  // the server handles it, and the header `latency` on the downlink. Steady
  // clocks and timers never fire early, so 2 x latency is a hard lower bound
  // (1 ms allowed for the clock's granularity); without the uplink delay the
  // header would come after one latency.
  StreamServerOptions o;
  o.link.latency_ms = 120;
  TestServer s(o);
  StreamClient c(s.client());
  auto t0 = std::chrono::steady_clock::now();
  c.connect();  // hello up, server hello down
  const auto ms = [](auto since) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
  };
  CHECK(ms(t0) >= 2 * 120 - 1);
  c.open_dataset("phantom");
  ViewParams p = view({1, 0, 0}, 32, 1);
  t0 = std::chrono::steady_clock::now();
  const uint64_t id = c.request_view(p);
  bool header = false;
  for (int i = 0; i < 200 && !header; ++i) {
    auto m = c.poll(50ms);
    header = m && m->has_view_header() && m->view_header().request_id() == id;
  }
  REQUIRE(header);
  const double round_trip = ms(t0);
  INFO("request -> view header " << round_trip << " ms with 120 ms each way");
  CHECK(round_trip >= 2 * 120 - 1);
  // Messages keep their order through the uplink: two requests sent back to
  // back are both handled (the second supersedes the first).
  const uint64_t a = c.request_view(view({0, 1, 0}, 32, 1));
  (void)a;
  const ViewSummary v = c.receive_view(c.request_view(view({0, 0, 1}, 32, 1)));
  CHECK(v.header.request_id() == a + 1);
  CHECK(v.stages.size() == 2);
}

TEST_CASE("stop() says goodbye to connected clients", "[stream]") {
  auto s = std::make_unique<TestServer>();
  StreamClient c(s->client());
  c.connect();
  s->server->stop(1000);
  auto e = wait_error(c);
  REQUIRE(e);
  CHECK(e->code() == v1::ERROR_SHUTTING_DOWN);
}

namespace {

// Reads view messages until the current view `id` is done; returns the band
// messages of `id` as they came (chunks) and the final image.
struct ChunkedView {
  std::vector<v1::Band> bands;
  ViewSummary summary;
};

ChunkedView receive_counting(StreamClient& c, const ViewParams& p) {
  ChunkedView out;
  const uint64_t id = c.request_view(p);
  const auto until = std::chrono::steady_clock::now() + 10s;
  while (std::chrono::steady_clock::now() < until) {
    auto m = c.poll(200ms, [&](const StageEvent& e) {
      StageEvent copy = e;
      copy.image = nullptr;
      out.summary.stages.push_back(copy);
    });
    if (!m) continue;
    if (m->has_view_header() && m->view_header().request_id() == id) out.summary.header = m->view_header();
    if (m->has_band() && m->band().request_id() == id) out.bands.push_back(m->band());
    if (m->has_view_done() && m->view_done().request_id() == id) {
      out.summary.done = m->view_done();
      break;
    }
  }
  REQUIRE(c.current_image());
  out.summary.final_image = *c.current_image();
  return out;
}

}  // namespace

TEST_CASE("bands arrive in chunks with unchanged images and version 1 gets whole bands", "[stream][chunks]") {
  StreamServerOptions o;
  o.chunk_bytes = 1000;
  TestServer s(o);
  StreamClient c(s.client());
  c.connect();
  CHECK(c.server_hello().version() == kProtocolVersion);  // raw bands are chunked from version 2 on
  c.open_dataset("phantom");
  const int M = 64, J = 2;
  const ChunkedView v = receive_counting(c, view({1, 0.4, 0.2}, M, J));
  const auto& h = v.summary.header;
  REQUIRE(h.bands_size() == 1 + 3 * J);
  // Band i comes as ceil(payload / 1000) chunks, consecutive, offsets contiguous.
  size_t expected_chunks = 0;
  for (const auto& b : h.bands()) expected_chunks += chunk_count(band_payload_bytes(static_cast<int>(b.size())), 1000);
  CHECK(v.bands.size() == expected_chunks);
  CHECK(v.bands.size() > static_cast<size_t>(h.bands_size()));
  uint32_t index = 0;
  uint64_t offset = 0;
  for (const auto& b : v.bands) {
    if (b.index() != index) {
      CHECK(offset == band_payload_bytes(static_cast<int>(h.bands(static_cast<int>(index)).size())));
      CHECK(b.index() == index + 1);
      index = b.index();
      offset = 0;
    }
    CHECK(b.chunk_offset() == offset);
    CHECK(b.payload().size() <= 1000);
    CHECK(b.band_bytes() == band_payload_bytes(static_cast<int>(b.size())));
    offset += b.payload().size();
  }
  CHECK(v.summary.done.bands_sent() == static_cast<uint32_t>(1 + 3 * J));  // bands, not chunks
  // One stage per level, reported when its last band's last chunk arrived.
  REQUIRE(v.summary.stages.size() == static_cast<size_t>(J + 1));
  CHECK(v.summary.stages.back().last);
  const Image direct = direct_image(h);
  CHECK(max_diff(v.summary.final_image, direct) <= kQuantTolerance * max_abs(direct));

  // A version-1 client negotiates 1 and gets one message per band; the
  // image is bit-identical (same bands, same reconstruction).
  StreamClientOptions old = s.client();
  old.max_version = old.min_version = 1;
  StreamClient c1(old);
  c1.connect();
  CHECK(c1.server_hello().version() == 1);
  c1.open_dataset("phantom");
  const ChunkedView w = receive_counting(c1, view({1, 0.4, 0.2}, M, J));
  CHECK(w.bands.size() == static_cast<size_t>(1 + 3 * J));
  for (const auto& b : w.bands) {
    CHECK(b.band_bytes() == 0);
    CHECK(b.payload().size() == band_payload_bytes(static_cast<int>(b.size())));
  }
  CHECK(max_diff(w.summary.final_image, v.summary.final_image) == 0);
  // chunk_bytes = 0 on a version-2 session: whole bands too.
  StreamServerOptions whole;
  whole.chunk_bytes = 0;
  TestServer s0(whole);
  StreamClient c0(s0.client());
  c0.connect();
  c0.open_dataset("phantom");
  const ChunkedView z = receive_counting(c0, view({1, 0.4, 0.2}, M, J));
  CHECK(z.bands.size() == static_cast<size_t>(1 + 3 * J));
  CHECK(max_diff(z.summary.final_image, v.summary.final_image) == 0);
}

namespace {

// Time from a superseding request to its first stage, sent while the old
// view's one 33 kB band (A_1 of M = 256) is on a 128 kbit/s link.
double supersede_latency_ms(size_t chunk_bytes, ViewSummary* second_view = nullptr) {
  StreamServerOptions o;
  o.link.kbps = 128;
  o.chunk_bytes = chunk_bytes;
  TestServer s(o);
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  ViewParams big = view({1, 0.3, 0.1}, 256, 1);
  big.interacting = true;  // A_1 only: one 128^2 band, 33280 payload bytes, ~2.1 s on the link
  const uint64_t first = c.request_view(big);
  bool header = false;
  for (int i = 0; i < 100 && !header; ++i) {
    auto m = c.poll(100ms);
    header = m && m->has_view_header() && m->view_header().request_id() == first;
  }
  REQUIRE(header);
  // Keep reading for 300 ms: the band is being written (~4.8 kB of it by then).
  const auto until = std::chrono::steady_clock::now() + 300ms;
  while (std::chrono::steady_clock::now() < until) (void)c.poll(20ms);
  ViewParams small = view({0, 1, 0.2}, 64, 1);
  small.interacting = true;  // A_1 of M = 64: 2176 bytes, ~0.14 s
  const ViewSummary v = c.render(small);
  REQUIRE(v.stages.size() == 1);
  if (second_view) *second_view = v;
  return v.stages[0].ms_since_request;
}

}  // namespace

TEST_CASE("a superseding request waits for one chunk, not a whole band, on a 128 kbit/s link", "[stream][chunks][shaping]") {
  ViewSummary second;
  const double chunked = supersede_latency_ms(4096, &second);
  const double whole = supersede_latency_ms(0);
  // Bound: the chunk being written (4096 B / 16000 B/s = 256 ms) plus the new
  // band (~2.2 kB, 136 ms) plus compute and scheduling; 4x the chunk time +
  // 200 ms = 1224 ms leaves room for a loaded machine and is still far below
  // the ~1.8 s that the rest of a whole 33 kB band takes.
  const double bound = 4 * 4096.0 / 16000 * 1000 + 200;
  INFO("first stage of the superseding view after " << chunked << " ms with 4096-byte chunks, " << whole
                                                     << " ms with whole bands; bound " << bound << " ms");
  CHECK(chunked <= bound);
  CHECK(whole > chunked);
  // The old view's partial band was dropped; the new image is right.
  const Image direct = direct_image(second.header, static_cast<int>(second.header.finest_level()));  // A_1 alone
  CHECK(max_diff(second.final_image, direct) <= kQuantTolerance * max_abs(direct));
  WARN("supersede latency at 128 kbit/s: " << chunked << " ms (4096-byte chunks), " << whole << " ms (whole bands)");
}

namespace {

namespace asio = boost::asio;

// A fake server on 127.0.0.1: answers the hello, and after the first view
// request sends `script`, then reads until the client closes.
class FakeServer {
 public:
  explicit FakeServer(std::vector<v1::ServerMessage> script)
      : acceptor_(io_, asio::ip::tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0)) {
    thread_ = std::thread([this, script = std::move(script)] {
      try {
        asio::ip::tcp::socket socket(io_);
        acceptor_.accept(socket);
        FrameDecoder decoder(kMaxClientFrameBytes);
        v1::ClientMessage m;
        char buffer[4096];
        const auto next = [&] {
          while (!decoder.next(m)) decoder.feed(buffer, socket.read_some(asio::buffer(buffer)));
        };
        next();
        v1::ServerMessage hello;
        hello.mutable_hello()->set_version(2);
        asio::write(socket, asio::buffer(encode_frame(hello, 1 << 20)));
        do next();
        while (!m.has_view_request());
        std::string out;
        for (const auto& f : script) out += encode_frame(f, 1 << 20);
        asio::write(socket, asio::buffer(out));
        for (;;) socket.read_some(asio::buffer(buffer));  // until the client closes (throws)
      } catch (const std::exception&) {
      }
    });
  }
  ~FakeServer() { thread_.join(); }
  uint16_t port() const { return acceptor_.local_endpoint().port(); }

 private:
  asio::io_context io_;
  asio::ip::tcp::acceptor acceptor_;
  std::thread thread_;
};

// M = 4, J = 1 (four 2 x 2 bands of 16 payload bytes), request id 1.
v1::ServerMessage fake_header() {
  v1::ServerMessage m;
  auto* h = m.mutable_view_header();
  h->set_request_id(1);
  h->set_dataset("fake");
  h->mutable_d()->set_x(1);
  h->mutable_u()->set_y(1);
  h->mutable_v()->set_z(1);
  h->set_size(4);
  h->set_pixel_size(1);
  h->set_levels(1);
  h->set_wavelet("haar");
  h->set_kernel("cubic");
  for (int k = 0; k < 4; ++k) {
    auto* b = h->add_bands();
    b->set_level(1);
    b->set_kind(static_cast<v1::BandKind>(k));
    b->set_size(2);
  }
  h->set_quantisation(v1::QUANTISATION_INT16_LE);
  h->set_finest_level(1);
  return m;
}

v1::ServerMessage fake_chunk(uint32_t index, uint64_t offset, size_t bytes, uint64_t band_bytes = 16) {
  v1::ServerMessage m;
  auto* b = m.mutable_band();
  b->set_request_id(1);
  b->set_level(1);
  b->set_kind(static_cast<v1::BandKind>(index));
  b->set_size(2);
  b->set_scale(1);
  b->set_index(index);
  b->set_chunk_offset(offset);
  b->set_band_bytes(band_bytes);
  b->set_payload(std::string(bytes, '\x01'));
  return m;
}

v1::ServerMessage fake_done() {
  v1::ServerMessage m;
  m.mutable_view_done()->set_request_id(1);
  m.mutable_view_done()->set_bands_sent(4);
  return m;
}

}  // namespace

TEST_CASE("malformed chunks from a server end the session with a clear error", "[stream][chunks][invalid]") {
  const auto run = [](std::vector<v1::ServerMessage> script) -> std::string {
    FakeServer fake(std::move(script));
    StreamClientOptions o;
    o.port = fake.port();
    o.timeout = 5s;
    StreamClient c(o);
    c.connect();
    std::string what;
    try {
      c.render(view({1, 0, 0}, 4, 1));
    } catch (const ProtocolError& e) {
      CHECK(e.code() == v1::ERROR_BAD_FRAME);
      what = e.what();
    }
    CHECK_FALSE(c.connected());  // the client closed: nothing after a bad chunk is trusted
    return what;
  };
  // The well-formed script first, so the failures below are about the chunks.
  {
    FakeServer fake({fake_header(), fake_chunk(0, 0, 8), fake_chunk(0, 8, 8), fake_chunk(1, 0, 16),
                     fake_chunk(2, 0, 16), fake_chunk(3, 0, 8), fake_chunk(3, 8, 8), fake_done()});
    StreamClientOptions o;
    o.port = fake.port();
    o.timeout = 5s;
    StreamClient c(o);
    c.connect();
    const ViewSummary v = c.render(view({1, 0, 0}, 4, 1));
    CHECK(v.stages.size() == 2);
    c.close();
  }
  CHECK_THAT(run({fake_header(), fake_chunk(0, 0, 8), fake_chunk(0, 12, 4)}), Catch::Contains("out of order"));
  CHECK_THAT(run({fake_header(), fake_chunk(0, 0, 8), fake_chunk(0, 4, 8)}), Catch::Contains("overlapping"));
  CHECK_THAT(run({fake_header(), fake_chunk(0, 0, 8, uint64_t{1} << 40)}), Catch::Contains("expected 16"));
  CHECK_THAT(run({fake_header(), fake_chunk(0, 0, 8), fake_chunk(0, 8, 12)}), Catch::Contains("runs past"));
  CHECK_THAT(run({fake_header(), fake_chunk(0, 0, 8), fake_chunk(1, 0, 16)}), Catch::Contains("chunks missing"));
  CHECK_THAT(run({fake_header(), fake_chunk(0, 0, 16), fake_chunk(1, 0, 8), fake_done()}),
             Catch::Contains("view done while band 1"));
}

