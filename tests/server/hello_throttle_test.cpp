// HelloThrottle (server/hello_throttle.h): the delay sequence
// 0, d, 2d, 4d, ... capped, per address; forgetting after a success or after
// forget_after without failures; the table bounded with the stalest entry
// dropped; invalid options refused. Time is passed in: no sleeps.

#include <catch2/catch.hpp>

#include <limits>
#include <string>

#include "common/error.h"
#include "server/hello_throttle.h"

using namespace fwvr;
using namespace std::chrono_literals;
using Clock = HelloThrottle::Clock;

namespace {

double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

}  // namespace

TEST_CASE("hello throttle: doubling from the initial delay, capped, per address", "[server][throttle]") {
  HelloThrottleOptions o;
  o.initial_delay_s = 0.1;
  o.max_delay_s = 1.0;
  HelloThrottle t(o);
  const auto now = Clock::now();
  CHECK(seconds(t.delay("10.0.0.1", now)) == 0);
  // After f failures: min(1, 0.1 * 2^(f - 1)).
  const double expected[] = {0.1, 0.2, 0.4, 0.8, 1.0, 1.0};
  for (double e : expected) {
    t.failed("10.0.0.1", now);
    CHECK(seconds(t.delay("10.0.0.1", now)) == Approx(e).epsilon(1e-9));
  }
  CHECK(seconds(t.delay("10.0.0.2", now)) == 0);  // another address
  CHECK(seconds(t.delay("10.0.0.10", now)) == 0);  // no prefix matching
  for (int i = 0; i < 1000; ++i) t.failed("10.0.0.1", now);  // the exponent saturates, no overflow
  CHECK(seconds(t.delay("10.0.0.1", now)) == Approx(1.0));
}

TEST_CASE("hello throttle: a success or forget_after without failures starts afresh", "[server][throttle]") {
  HelloThrottleOptions o;
  o.forget_after_s = 60;
  HelloThrottle t(o);
  const auto now = Clock::now();
  t.failed("a", now);
  t.failed("a", now);
  t.failed("b", now);
  CHECK(seconds(t.delay("a", now)) == Approx(0.2));
  t.succeeded("a");
  CHECK(seconds(t.delay("a", now)) == 0);
  CHECK(seconds(t.delay("b", now)) == Approx(0.1));  // b keeps its failure
  CHECK(seconds(t.delay("b", now + 59s)) == Approx(0.1));
  CHECK(seconds(t.delay("b", now + 60s)) == 0);
  CHECK(t.size() == 0);  // both entries gone: the table does not keep forgotten addresses
  // A failure after the forget time counts from one again.
  t.failed("c", now);
  t.failed("c", now);
  t.failed("c", now + 61s);
  CHECK(seconds(t.delay("c", now + 61s)) == Approx(0.1));
}

TEST_CASE("hello throttle: the table is bounded, a new address replaces the stalest", "[server][throttle]") {
  HelloThrottleOptions o;
  o.max_addresses = 3;
  HelloThrottle t(o);
  const auto now = Clock::now();
  t.failed("old", now);
  t.failed("mid", now + 1s);
  t.failed("new", now + 2s);
  t.failed("old", now + 3s);  // "old" is now the freshest
  t.failed("next", now + 4s);
  CHECK(t.size() == 3);
  CHECK(seconds(t.delay("mid", now + 4s)) == 0);  // dropped: the stalest last failure
  CHECK(seconds(t.delay("old", now + 4s)) == Approx(0.2));
  CHECK(seconds(t.delay("new", now + 4s)) == Approx(0.1));
  CHECK(seconds(t.delay("next", now + 4s)) == Approx(0.1));
  for (int i = 0; i < 100; ++i) t.failed("x" + std::to_string(i), now + 5s);
  CHECK(t.size() == 3);
}

TEST_CASE("hello throttle: invalid options", "[server][throttle][invalid]") {
  HelloThrottleOptions o;
  o.initial_delay_s = 2;
  o.max_delay_s = 1;
  CHECK_THROWS_AS(HelloThrottle(o), Error);
  o = {};
  o.initial_delay_s = -1;
  CHECK_THROWS_AS(HelloThrottle(o), Error);
  o = {};
  o.max_delay_s = std::numeric_limits<double>::infinity();
  CHECK_THROWS_AS(HelloThrottle(o), Error);
  o = {};
  o.forget_after_s = 0;
  CHECK_THROWS_AS(HelloThrottle(o), Error);
  o = {};
  o.max_addresses = 0;
  CHECK_THROWS_AS(HelloThrottle(o), Error);
  o = {};
  o.initial_delay_s = 0;
  o.max_delay_s = 0;  // allowed: no slowdown
  HelloThrottle off(o);
  off.failed("a", Clock::now());
  CHECK(seconds(off.delay("a", Clock::now())) == 0);
}
