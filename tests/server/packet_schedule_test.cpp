// Packet selection of the embedded stream (server/packet_schedule.h):
// resume from the client's held bytes, byte budget, target PSNR and the
// interacting default, each against a brute-force walk of the rule.

#include <catch2/catch.hpp>

#include <random>

#include "server/phantom.h"
#include "common/wire.h"
#include "server/packet_schedule.h"

using namespace fwvr;

namespace {

std::vector<PacketInfo> stream(const std::vector<uint32_t>& sizes) {
  std::vector<PacketInfo> out;
  uint64_t at = 0;
  for (size_t i = 0; i < sizes.size(); ++i) {
    out.push_back({at, sizes[i], static_cast<uint64_t>(i + 1), 20.0f + 5.0f * static_cast<float>(i)});
    at += sizes[i];
  }
  return out;
}

}  // namespace

TEST_CASE("packet selection: held bytes, budget and target", "[packets]") {
  const auto s = stream({100, 200, 300, 400});  // ends 100 300 600 1000; 20 25 30 35 dB
  SECTION("nothing held, no limit: the whole stream") {
    const auto r = select_packets(s, 0, 0, 0);
    CHECK(r.first == 0);
    CHECK(r.end == 4);
    CHECK(r.resume_offset == 0);
    CHECK(r.stop_offset == 1000);
    CHECK(r.stop == v1::STOP_END);
  }
  SECTION("held prefix: resume at the first packet not held") {
    const auto r = select_packets(s, 300, 0, 0);
    CHECK(r.first == 2);
    CHECK(r.resume_offset == 300);
    CHECK(r.stop_offset == 1000);
    const auto inside = select_packets(s, 350, 0, 0);  // inside packet 2: it is sent again, the client trims
    CHECK(inside.first == 2);
    CHECK(inside.resume_offset == 300);
    const auto all = select_packets(s, 5000, 0, 0);  // more than the stream: clamped
    CHECK(all.first == 4);
    CHECK(all.end == 4);
    CHECK(all.resume_offset == 1000);
    CHECK(all.stop == v1::STOP_END);
  }
  SECTION("budget: whole packets up to it, at least one") {
    const auto r = select_packets(s, 0, 650, 0);
    CHECK(r.end == 3);
    CHECK(r.stop_offset == 600);
    CHECK(r.stop == v1::STOP_BUDGET);
    const auto exact = select_packets(s, 0, 600, 0);
    CHECK(exact.end == 3);
    const auto tiny = select_packets(s, 100, 10, 0);
    CHECK(tiny.first == 1);
    CHECK(tiny.end == 2);
    CHECK(tiny.stop == v1::STOP_BUDGET);
  }
  SECTION("target: up to the first packet that reaches it") {
    const auto r = select_packets(s, 0, 0, 26);  // 20, 25, 30 dB: the third reaches it
    CHECK(r.end == 3);
    CHECK(r.stop == v1::STOP_TARGET);
    const auto reached = select_packets(s, 300, 0, 25);  // held bytes already give 25 dB
    CHECK(reached.first == reached.end);
    CHECK(reached.stop == v1::STOP_TARGET);
    const auto last = select_packets(s, 0, 0, 35);
    CHECK(last.end == 4);
    CHECK(last.stop == v1::STOP_END);
    const auto beyond = select_packets(s, 0, 0, 90);  // never reached: the whole stream
    CHECK(beyond.end == 4);
    CHECK(beyond.stop == v1::STOP_END);
  }
}

TEST_CASE("packet selection agrees with a brute-force walk on random streams", "[packets]") {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 500; ++trial) {
    std::vector<uint32_t> sizes(1 + rng() % 20);
    for (auto& n : sizes) n = 1 + rng() % 600;
    const auto s = stream(sizes);
    const uint64_t total = s.back().offset + s.back().size;
    const uint64_t held = rng() % (total + 50);
    const uint64_t budget = rng() % 3 == 0 ? 0 : rng() % 3000;
    const double target = rng() % 3 == 0 ? 0 : 15.0 + rng() % 100;
    const auto r = select_packets(s, held, budget, target);
    // Brute force: mark every byte sent; check the rule packet by packet.
    std::vector<int> sent(s.size(), 0);
    for (size_t i = r.first; i < r.end; ++i) sent[i] = 1;
    uint64_t payload = 0;
    for (size_t i = 0; i < s.size(); ++i) {
      const bool held_whole = s[i].offset + s[i].size <= std::min(held, total);
      if (held_whole) CHECK(sent[i] == 0);  // no byte the client has, unless it holds part of a packet
      if (sent[i]) payload += s[i].size;
    }
    if (budget > 0 && r.end > r.first + 1) CHECK(payload <= budget);
    if (r.stop == v1::STOP_BUDGET) CHECK(payload + s[r.end].size > budget);
    if (target > 0 && r.end > r.first) {
      for (size_t i = r.first; i + 1 < r.end; ++i) CHECK(s[i].psnr_db < target);
    }
    if (r.stop == v1::STOP_END) CHECK(r.end == s.size());
    // Contiguous: what the client holds plus what is sent is a prefix.
    if (r.end > r.first) CHECK(s[r.first].offset <= held);
  }
}

TEST_CASE("interacting budget from the client's rate, interval and round trip", "[packets]") {
  v1::ViewRequest r;
  CHECK(interacting_budget(r, 1234) == 1234);  // nothing measured: the server's default
  r.set_link_bytes_per_second(16000);         // 128 kbit/s
  r.set_frame_interval_ms(125);               // 8 pictures a second
  r.set_round_trip_ms(50);
  CHECK(interacting_budget(r, 1234) == 1200);  // 16000 B/s x 75 ms
  r.set_round_trip_ms(200);                   // round trip above the interval: half the interval
  CHECK(interacting_budget(r, 1234) == 1000);
  r.set_link_bytes_per_second(100);
  CHECK(interacting_budget(r, 1234) == 256);  // floor
  r.set_frame_interval_ms(-1);
  CHECK_THROWS_AS(check_rate_fields(r), ProtocolError);
  r.set_frame_interval_ms(100);
  r.set_target_psnr_db(std::nan(""));
  CHECK_THROWS_AS(check_rate_fields(r), ProtocolError);
}

TEST_CASE("stream key: equal for equal views and different otherwise", "[packets]") {
  DatasetRegistry reg;
  SpectrumOptions o;
  o.threads = 1;
  reg.add("phantom", voxelise_phantom({16, 16, 16}), o);
  const Dataset& d = *reg.find("phantom");
  v1::ViewRequest q;
  q.set_request_id(1);
  q.mutable_direction()->set_x(1);
  q.mutable_direction()->set_y(0.25);
  q.set_size(32);
  q.set_levels(2);
  q.set_fit(true);
  const ViewPlan a = plan_view(q, d, 0, ViewLimits{});
  q.set_request_id(2);
  q.set_interacting(true);
  ViewPlan b = plan_view(q, d, 0, ViewLimits{});
  b.finest_level = a.finest_level;  // the session plans coded views with every band
  CHECK(stream_key(a, "c1") == stream_key(b, "c1"));
  CHECK(stream_key(a, "c1") != stream_key(a, "c2"));
  q.mutable_direction()->set_y(0.2500001);
  const ViewPlan c = plan_view(q, d, 0, ViewLimits{});
  CHECK(stream_key(a, "c1") != stream_key(c, "c1"));
  q.mutable_direction()->set_y(0.25);
  q.set_levels(1);
  const ViewPlan h = plan_view(q, d, 0, ViewLimits{});
  q.set_wavelet("cdf97");
  const ViewPlan w = plan_view(q, d, 0, ViewLimits{});
  CHECK(stream_key(h, "c1") != stream_key(a, "c1"));
  CHECK(stream_key(h, "c1") != stream_key(w, "c1"));
}
