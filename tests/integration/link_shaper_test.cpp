// LinkShaper (server/link_shaper.h) on a virtual clock: send times follow
// bytes / rate, the latency is added once (not per chunk), idle time refills
// the bucket up to its depth only.

#include <catch2/catch.hpp>

#include "server/link_shaper.h"

using namespace fwvr;
using Clock = LinkShaper::Clock;

namespace {

double ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

}  // namespace

TEST_CASE("a transfer takes bytes / rate + latency", "[shaper]") {
  const Clock::time_point t0{};
  LinkShape shape;
  shape.kbps = 128;  // 16000 bytes/s
  shape.latency_ms = 50;
  shape.burst_bytes = 1000;
  LinkShaper shaper(shape, t0);
  Clock::time_point last;
  for (int i = 0; i < 160; ++i) last = shaper.schedule(1000, t0);  // 160 kB queued at t0
  // The first 1000 bytes ride on the full bucket; the other 159000 take 9.9375 s.
  CHECK(ms(last - t0) == Approx(159000.0 / 16000 * 1000 + 50).epsilon(1e-6));
}

TEST_CASE("idle time refills the bucket only to its depth", "[shaper]") {
  const Clock::time_point t0{};
  LinkShape shape;
  shape.kbps = 8;  // 1000 bytes/s
  shape.burst_bytes = 500;
  LinkShaper shaper(shape, t0);
  CHECK(ms(shaper.schedule(500, t0) - t0) == Approx(0));
  CHECK(ms(shaper.schedule(500, t0) - t0) == Approx(500));
  // 10 s idle: the bucket holds 500 bytes again, not 10000.
  const Clock::time_point later = t0 + std::chrono::seconds(10);
  CHECK(ms(shaper.schedule(500, later) - later) == Approx(0));
  CHECK(ms(shaper.schedule(500, later) - later) == Approx(500));
}

TEST_CASE("latency only: every chunk is delayed by the same amount", "[shaper]") {
  const Clock::time_point t0{};
  LinkShape shape;
  shape.latency_ms = 100;
  LinkShaper shaper(shape, t0);
  CHECK(ms(shaper.schedule(100000, t0) - t0) == Approx(100));
  CHECK(ms(shaper.schedule(100000, t0 + std::chrono::milliseconds(30)) - t0) == Approx(130));
}

TEST_CASE("bad shapes are refused", "[shaper]") {
  LinkShape a;
  a.kbps = -1;
  CHECK_THROWS(LinkShaper(a));
  LinkShape b;
  b.latency_ms = 1e9;
  CHECK_THROWS(LinkShaper(b));
}
