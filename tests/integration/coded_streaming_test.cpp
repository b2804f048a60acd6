// Protocol v3 end to end: coded views (CODING_EMBEDDED) from an in-process
// StreamServer to a StreamClient, against the engine's direct path; raw mode
// and version-2 clients on the same server; budget, target, cache resume and
// supersede; hostile packets through a tampering proxy. Every wait is
// bounded; the phantom is small (32^3).

#include <catch2/catch.hpp>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>

#include <atomic>
#include <functional>
#include <map>
#include <cmath>
#include <thread>

#include "client/stream_client.h"
#include "common/coding/coded_layout.h"
#include "render/image_metrics.h"
#include "common/image_synthesis.h"
#include "server/phantom.h"
#include "common/wire.h"
#include "client/fourier_wavelet_reconstruction.h"
#include "server/coded_view.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/slice_extractor.h"
#include "server/stream_server.h"
#include "tests/support/stream_fixture.h"
#include "tests/support/tampering_proxy.h"

using namespace fwvr;
using namespace std::chrono_literals;
using fwvr::testing::direct_image;
using Server = fwvr::testing::TestServer;

namespace {

ViewParams view(Vec3 d, int size, int levels, const std::string& wavelet = "haar") {
  return fwvr::testing::fit_view(d, size, levels, wavelet);
}

// Every message of one view, with the stage events.
struct Recorded {
  ViewSummary summary;
  std::vector<v1::CodedPacket> packets;
};

Recorded record(StreamClient& c, uint64_t id) {
  Recorded r;
  const auto until = std::chrono::steady_clock::now() + 20s;
  std::vector<StageEvent> stages;
  while (std::chrono::steady_clock::now() < until) {
    auto m = c.poll(200ms, [&](const StageEvent& e) {
      StageEvent copy = e;
      copy.image = nullptr;
      r.summary.stages.push_back(copy);
      r.summary.final_image = *e.image;
    });
    if (!m) continue;
    if (m->has_packet() && m->packet().request_id() == id) r.packets.push_back(m->packet());
    if (m->has_view_header() && m->view_header().request_id() == id) r.summary.header = m->view_header();
    if (m->has_error()) FAIL("server error: " << m->error().message());
    if (m->has_view_done() && m->view_done().request_id() == id) {
      r.summary.done = m->view_done();
      // An open header (version 5) gets its length from the ViewDone, as
      // StreamClient::render's summary does.
      if (r.summary.header.stream_open() && !r.summary.done.cancelled()) {
        r.summary.header.set_stream_bytes(r.summary.done.stream_bytes());
        r.summary.header.set_stream_packets(r.summary.done.stream_packets());
        r.summary.header.set_stop_offset(r.summary.done.stream_end());
      }
      break;
    }
  }
  return r;
}

uint64_t payload_bytes(const std::vector<v1::CodedPacket>& packets) {
  uint64_t n = 0;
  for (const auto& p : packets) n += p.payload().size();
  return n;
}

}  // namespace

TEST_CASE("coded views: whole stream close to the direct picture and PSNR estimates that rise", "[coded]") {
  Server s;
  StreamClient c(s.client());
  c.connect();
  CHECK(c.server_hello().version() == kProtocolVersion);
  c.open_dataset("phantom");
  for (const char* wavelet : {"haar", "cdf97"}) {
    const int J = std::string(wavelet) == "haar" ? 3 : 2;  // cdf97 at M = 64: J <= 2
    const Recorded r = record(c, c.request_view(view({1, 0.3, 0.2}, 64, J, wavelet)));
    const v1::ViewHeader& h = r.summary.header;
    INFO(wavelet);
    REQUIRE(h.coding() == v1::CODING_EMBEDDED);
    CHECK(h.resume_offset() == 0);
    CHECK(h.stop_offset() == h.stream_bytes());
    CHECK(r.summary.done.stop() == v1::STOP_END);
    CHECK(r.summary.done.stream_end() == h.stream_bytes());
    CHECK(r.packets.size() == h.stream_packets());
    // Consecutive byte ranges, <= 600 payload bytes, frames below 800 bytes.
    uint64_t at = 0;
    float last_psnr = 0;
    for (const auto& p : r.packets) {
      CHECK(p.offset() == at);
      at += p.payload().size();
      CHECK(p.payload().size() <= 600);
      v1::ServerMessage m;
      *m.mutable_packet() = p;
      CHECK(frame_size(m.ByteSizeLong()) <= 800);
      CHECK(p.psnr_db() >= last_psnr);
      last_psnr = p.psnr_db();
    }
    CHECK(at == h.stream_bytes());
    REQUIRE_FALSE(r.summary.stages.empty());
    CHECK(r.summary.stages.back().last);
    CHECK(r.summary.stages.back().stream_bytes == h.stream_bytes());
    // Refreshes are bounded: fewer pictures than packets (unshaped loopback
    // delivers the packets in a burst), every one coded.
    CHECK(r.summary.stages.size() <= r.packets.size());
    for (const auto& e : r.summary.stages) CHECK(e.coded);
    // The stream is coded to 80 dB of the image range; 60 dB against the
    // direct float picture leaves room for the estimate's error on cdf97 and
    // fails for a missing band or level (< 40 dB).
    const Image direct = direct_image(h);
    const double p = psnr(r.summary.final_image, direct);
    INFO("PSNR of the whole coded stream against the direct picture: " << p << " dB, estimate "
                                                                        << r.summary.done.psnr_db());
    CHECK(p >= 60);
  }
}

namespace {

// The phantom's coded M^2 view (1, 0.3, 0.2) of `wavelet` at J, for a
// client of protocol `version`; `layout` gets its parsed header.
Recorded coded_view_at_version(Server& s, uint32_t version, const char* wavelet, int J, coding::CodedLayout& layout,
                               int M = 64) {
  StreamClientOptions o = s.client();
  o.max_version = version;
  StreamClient c(o);
  c.connect();
  REQUIRE(c.server_hello().version() == version);
  c.open_dataset("phantom");
  Recorded r = record(c, c.request_view(view({1, 0.3, 0.2}, M, J, wavelet)));
  const v1::ViewHeader& h = r.summary.header;
  REQUIRE(h.coding() == v1::CODING_EMBEDDED);
  const std::string& l = h.layout();
  layout = coding::parse_layout(std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(l.data()), l.size()));
  return r;
}

}  // namespace

TEST_CASE("a version 3-5 client gets the coded form it decodes, a version-6 client the default form",
          "[coded][compat]") {
  // server/coded_view.h CoderForm: option bits 1-3 (zero-block cleanup,
  // packed refinement, one estimator) only from version 6 on; a decoder
  // built before them refuses the bits. Both forms hold the same
  // coefficients once every step has run, so the pictures agree to float
  // rounding (the refreshes fall at other steps, so the FWR adds the changes
  // in another grouping), and the two streams are different bytes with
  // different keys.
  Server s;
  std::map<uint32_t, Recorded> got;
  for (const uint32_t version : {3u, 5u, kFirstFastCoderVersion}) {
    coding::CodedLayout layout;
    got[version] = coded_view_at_version(s, version, "cdf97", 2, layout);
    const v1::ViewHeader& h = got[version].summary.header;
    INFO("version " << version << ", coder " << h.coder());
    const bool v6 = version >= kFirstFastCoderVersion;
    CHECK(layout.lazy_refinement);
    CHECK(layout.spatial_levels == 2);
    CHECK(layout.zero_block == v6);
    CHECK(layout.packed_refinement == v6);
    CHECK(layout.one_estimator == v6);
    CHECK(h.coder() == coder_name(v6 ? CoderForm::kV6 : CoderForm::kV3));
    CHECK(got[version].summary.done.stop() == v1::STOP_END);
  }
  const v1::ViewHeader& h3 = got[3].summary.header;
  const v1::ViewHeader& h5 = got[5].summary.header;
  const v1::ViewHeader& h6 = got[kFirstFastCoderVersion].summary.header;
  CHECK(h3.stream_key() == h5.stream_key());
  CHECK(h3.stream_bytes() == h5.stream_bytes());
  CHECK(h5.stream_key() != h6.stream_key());
  CHECK(h5.layout() != h6.layout());
  const Image& a = got[5].summary.final_image;
  const Image& b = got[kFirstFastCoderVersion].summary.final_image;
  REQUIRE(a.width == b.width);
  REQUIRE(a.height == b.height);
  // 120 dB of the picture's own range is float rounding (2^-20 of it);
  // a missing plane of one band would be below 90 dB.
  const double p = psnr(b, a);
  INFO("version 5 against version 6 picture: " << p << " dB");
  CHECK(p >= 120);
}

TEST_CASE("detail prediction by client version: Haar from version 7, spline2 from version 8, never cdf97",
          "[coded][compat]") {
  // server/coded_view.h CoderForm::kV7 and kV8: layout option bit 4 on Haar
  // views from version 7, on spline2 views from version 8; an older decoder
  // refuses the bit on those wavelets. A predicted and an unpredicted stream
  // code other coefficients (the predicted details), so their pictures
  // agree to the final quantisation, not to float rounding: both end near
  // the 80 dB step of the image's range (measured at 76 dB of each other
  // for Haar and spline2; allowed 65 dB), the predicted one in fewer bytes
  // (3,813 -> 3,093 for Haar's 64^2 view, 6,567 -> 3,826 for spline2's 128^2).
  Server s;
  for (const char* wavelet : {"haar", "spline2", "cdf97"}) {
    const Wavelet w = parse_wavelet(wavelet);
    std::map<uint32_t, Recorded> got;
    for (const uint32_t version : {kFirstFastCoderVersion, kFirstHaarPredictionVersion, kFirstSpline2PredictionVersion}) {
      coding::CodedLayout layout;
      // The level-J reach needs 4 R_J <= M: spline2 J = 2 at 128^2, cdf97 J = 2 at 64^2.
      got[version] = w == Wavelet::kSpline2 ? coded_view_at_version(s, version, wavelet, 2, layout, 128)
                     : w == Wavelet::kCdf97 ? coded_view_at_version(s, version, wavelet, 2, layout)
                                            : coded_view_at_version(s, version, wavelet, 3, layout);
      const v1::ViewHeader& h = got[version].summary.header;
      INFO(wavelet << ", version " << version << ", coder " << h.coder());
      const bool predicted = (w == Wavelet::kHaar && version >= kFirstHaarPredictionVersion) ||
                             (w == Wavelet::kSpline2 && version >= kFirstSpline2PredictionVersion);
      CHECK(layout.wavelet == w);
      CHECK(layout.zero_block);
      CHECK(layout.detail_prediction == predicted);
      CHECK(h.coder() == coder_name(coder_form(version)));
      CHECK(got[version].summary.done.stop() == v1::STOP_END);
    }
    const v1::ViewHeader& h6 = got[kFirstFastCoderVersion].summary.header;
    const v1::ViewHeader& h8 = got[kFirstSpline2PredictionVersion].summary.header;
    CHECK(h6.stream_key() != h8.stream_key());
    INFO(wavelet << " stream bytes: v6 " << h6.stream_bytes() << ", v8 " << h8.stream_bytes());
    if (w == Wavelet::kCdf97) CHECK(h8.stream_bytes() == h6.stream_bytes());
    else CHECK(h8.stream_bytes() < h6.stream_bytes());
    if (w == Wavelet::kSpline2)  // version 7: spline2 unpredicted, kV6's bytes
      CHECK(got[kFirstHaarPredictionVersion].summary.header.stream_bytes() == h6.stream_bytes());
    const Image& a = got[kFirstFastCoderVersion].summary.final_image;
    const Image& b = got[kFirstSpline2PredictionVersion].summary.final_image;
    REQUIRE(a.width == b.width);
    const double p = psnr(b, a);
    INFO(wavelet << ": stream bytes v6 " << h6.stream_bytes() << ", v8 " << h8.stream_bytes()
                 << "; version 6 against version 8 picture: " << p << " dB");
    CHECK(p >= 65);
  }
}

TEST_CASE("raw mode and a version-2 client still work against the v3 server", "[coded][compat]") {
  Server s;
  const ViewParams p = view({1, 0.3, 0.2}, 64, 2);
  // v3 client asking for raw bands.
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  ViewParams raw = p;
  raw.coding = "raw";
  const ViewSummary a = c.render(raw);
  CHECK(a.header.coding() == v1::CODING_RAW);
  CHECK(a.header.quantisation() == v1::QUANTISATION_INT16_LE);
  CHECK(a.stages.size() == 3);
  // Version-2 client (max_version 2): today's chunked int16 bands, no coding field.
  StreamClientOptions o2 = s.client();
  o2.max_version = 2;
  StreamClient old(o2);
  old.connect();
  CHECK(old.server_hello().version() == 2);
  old.open_dataset("phantom");
  const ViewSummary b = old.render(p);  // coding "" = the server's default, raw for v2
  CHECK(b.header.coding() == v1::CODING_DEFAULT);
  CHECK(b.header.quantisation() == v1::QUANTISATION_INT16_LE);
  CHECK(b.stages.size() == 3);
  const Image direct = direct_image(b.header);
  CHECK(psnr(b.final_image, direct) >= 80);  // int16 per band: ~90 dB
  CHECK(a.final_image.pixels == b.final_image.pixels);  // the same bands, chunked alike
  // A v2 session asking for the coded stream is refused, the session goes on.
  ViewParams coded = p;
  coded.coding = "embedded";
  CHECK_THROWS_AS(old.render(coded), ProtocolError);
  CHECK(old.render(p).stages.size() == 3);
}

TEST_CASE("byte budget and target PSNR stop the coded stream at packet boundaries", "[coded]") {
  Server s;
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  ViewParams p = view({0.2, 1, 0.4}, 64, 3);
  p.resume = false;
  p.byte_budget = 1000;
  const Recorded b = record(c, c.request_view(p));
  CHECK(b.summary.done.stop() == v1::STOP_BUDGET);
  CHECK(payload_bytes(b.packets) <= 1000);
  CHECK(b.summary.done.stream_end() == payload_bytes(b.packets));
  CHECK(b.summary.header.stop_offset() == b.summary.done.stream_end());
  REQUIRE_FALSE(b.summary.stages.empty());
  CHECK(b.summary.stages.back().last);

  p.byte_budget = 0;
  p.target_psnr_db = 35;
  const Recorded t = record(c, c.request_view(p));
  CHECK(t.summary.done.stop() == v1::STOP_TARGET);
  REQUIRE(t.packets.size() >= 1);
  CHECK(t.packets.back().psnr_db() >= 35);
  if (t.packets.size() > 1) CHECK(t.packets[t.packets.size() - 2].psnr_db() < 35);
  CHECK(t.summary.header.stop_offset() < t.summary.header.stream_bytes());
}

TEST_CASE("cache resume: the settled view after an interacting one sends no byte the client has", "[coded][resume]") {
  Server s;
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  ViewParams p = view({1, 0.45, 0.25}, 64, 3);
  p.interacting = true;  // the server's default budget (1024 bytes)
  const Recorded drag = record(c, c.request_view(p));
  CHECK(drag.summary.header.interacting());
  CHECK(drag.summary.done.stop() == v1::STOP_BUDGET);
  const uint64_t held = drag.summary.done.stream_end();
  CHECK(held == payload_bytes(drag.packets));
  CHECK(held <= 1024);

  p.interacting = false;
  const Recorded settled = record(c, c.request_view(p));
  const v1::ViewHeader& h = settled.summary.header;
  CHECK(h.stream_key() == drag.summary.header.stream_key());
  CHECK(h.resume_offset() == held);
  REQUIRE_FALSE(settled.packets.empty());
  CHECK(settled.packets.front().offset() == held);  // nothing the client has
  CHECK(held + payload_bytes(settled.packets) == h.stream_bytes());
  CHECK(settled.summary.done.stop() == v1::STOP_END);

  // The resumed picture is the one a fresh client gets for the whole stream.
  StreamClient fresh(s.client());
  fresh.connect();
  fresh.open_dataset("phantom");
  const Recorded whole = record(fresh, fresh.request_view(p));
  CHECK(whole.summary.header.resume_offset() == 0);
  CHECK(whole.summary.header.stream_key() == h.stream_key());
  CHECK(psnr(settled.summary.final_image, whole.summary.final_image) >= 100);

  // A different view does not resume; nor does a client that does not ask.
  ViewParams other = p;
  other.direction = {1, 0.45, 0.26};
  const Recorded o = record(c, c.request_view(other));
  CHECK(o.summary.header.resume_offset() == 0);
  CHECK(o.summary.header.stream_key() != h.stream_key());
  ViewParams again = other;
  again.resume = false;
  CHECK(record(c, c.request_view(again)).summary.header.resume_offset() == 0);
}

TEST_CASE("supersede on a 128 kbit/s link with a 50 ms round trip: at most one frame of stale data", "[coded][shaping]") {
  StreamServerOptions o;
  o.link.kbps = 128;
  o.link.latency_ms = 25;  // each way
  Server s(o);
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  // A 128^2 J = 3 view: a stream of many packets, seconds on this link.
  const uint64_t first = c.request_view(view({1, 0.3, 0.2}, 128, 3));
  int packets = 0;
  for (int i = 0; i < 200 && packets < 5; ++i) {
    auto m = c.poll(50ms);
    if (m && m->has_packet() && m->packet().request_id() == first) ++packets;
  }
  REQUIRE(packets == 5);
  uint64_t stale_after_send = 0;
  const uint64_t second = c.request_view(view({0, 1, 0.2}, 64, 2));
  bool header = false;
  for (int i = 0; i < 400 && !header; ++i) {
    size_t bytes = 0;
    auto m = c.read_message(50ms, &bytes);
    if (!m) continue;
    if (m->has_packet() && m->packet().request_id() == first) stale_after_send += bytes;
    header = m->has_view_header() && m->view_header().request_id() == second;
  }
  REQUIRE(header);
  const auto stats = s.server->session_stats();
  REQUIRE(stats.size() == 1);
  // Server side: after the supersede only the frame being written went out.
  CHECK(stats.front().max_stale_frames <= 1);
  CHECK(stats.front().max_stale_bytes <= 800);
  // Client side this adds what was already on the emulated line when the
  // request left (about rate x round trip); reported, not asserted (timing).
  WARN("old view's bytes received after the superseding request was sent: " << stale_after_send
                                                                             << " (rate x round trip = 800)");
}

using fwvr::testing::TamperingProxy;

TEST_CASE("a hostile coded payload ends that view with a clear error, the session and the server go on", "[coded][invalid]") {
  Server s;
  const ViewParams p = view({1, 0.3, 0.2}, 64, 3);
  struct Case {
    const char* name;
    std::function<void(v1::CodedPacket&)> tamper;  // on request 1's packets
    const char* message;  // part of the error; "" = garbage: an error or none, never a crash
    uint32_t version = kProtocolVersion;  // the client's max_version
  };
  const std::vector<Case> cases = {
      {"steps beyond the schedule", [](v1::CodedPacket& k) { if (k.index() == 1) k.set_steps(uint64_t{1} << 40); },
       "coded view"},
      {"a gap in the offsets", [](v1::CodedPacket& k) { if (k.index() == 2) k.set_offset(k.offset() + 7); },
       "coded view"},
      // Version 4's closed header sets a stop offset; version 5's open one
      // has none, so the same packet is a gap there.
      {"past the stop offset", [](v1::CodedPacket& k) { if (k.index() == 1) k.set_offset(k.offset() + (1u << 30)); },
       "stop offset", 4},
      {"past the held bytes of an open stream",
       [](v1::CodedPacket& k) { if (k.index() == 1) k.set_offset(k.offset() + (1u << 30)); }, "coded view"},
      {"random payload bytes", [](v1::CodedPacket& k) {
         std::string bytes = k.payload();
         for (size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<char>((i * 2654435761u) >> 13);
         k.set_payload(bytes);
       }, ""},
  };
  for (const Case& t : cases) {
    INFO(t.name);
    TamperingProxy proxy(s.server->port(), [&t](v1::ServerMessage& m) {
      if (m.has_packet() && m.packet().request_id() == 1) t.tamper(*m.mutable_packet());
      return true;
    });
    StreamClientOptions options = Server::client_at(proxy.port());
    options.max_version = t.version;
    StreamClient c(options);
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
    if (*t.message) {
      CHECK(what.find(t.message) != std::string::npos);
    } else if (!what.empty()) {
      // Garbage decodes to garbage until a packet claims more steps than
      // its bytes can hold, which the decoder notices.
      CHECK(what.find("coded view") != std::string::npos);
    }
    UNSCOPED_INFO(t.name << ": " << what);
    CHECK(c.connected());
    // The same session goes on: request 2 passes the proxy untouched (another
    // view: undetectable garbage would otherwise be resumed from).
    ViewParams q = p;
    q.direction = {0.3, 1, 0.2};
    const ViewSummary v = c.render(q);
    REQUIRE_FALSE(v.stages.empty());
    CHECK(psnr(v.final_image, direct_image(v.header)) >= 60);
  }
  // And the server serves others as before.
  StreamClient other(s.client());
  other.connect();
  other.open_dataset("phantom");
  CHECK_FALSE(other.render(p).stages.empty());
}
