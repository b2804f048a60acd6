// Request throttle: at most one request per interval, the last change never
// lost, and an out-of-band send resets the slot.

#include <catch2/catch.hpp>

#include "client/viewer/request_throttle.h"

using namespace fwvr;

TEST_CASE("first change goes out at once, later ones at most every interval", "[viewer]") {
  RequestThrottle t(50);
  CHECK_FALSE(t.take_due(0));  // nothing pending
  CHECK(t.wait_ms(0) < 0);
  t.change();
  CHECK(t.take_due(0));
  // A mouse event every 5 ms for one second: 20 (at 0, 50, ..., 950) + the
  // trailing one make 21 requests, never two within 50 ms.
  int sent = 1;
  double last = 0;
  for (int ms = 5; ms <= 1000; ms += 5) {
    t.change();
    if (t.take_due(ms)) {
      CHECK(ms - last >= 50);
      last = ms;
      ++sent;
    }
  }
  CHECK(sent == 21);
}

TEST_CASE("a change inside the interval stays pending until its slot", "[viewer]") {
  RequestThrottle t(50);
  t.change();
  CHECK(t.take_due(100));
  t.change();  // mouse moved at 110, then stopped
  CHECK_FALSE(t.take_due(110));
  CHECK(t.pending());
  CHECK(t.wait_ms(110) == Approx(40));
  CHECK_FALSE(t.take_due(149));
  CHECK(t.take_due(150));  // the trailing request
  CHECK_FALSE(t.pending());
  CHECK_FALSE(t.take_due(500));
}

TEST_CASE("sent() counts for the interval and drops the pending change", "[viewer]") {
  RequestThrottle t(50);
  t.change();
  t.sent(10);  // e.g. the settled request on release
  CHECK_FALSE(t.pending());
  t.change();
  CHECK_FALSE(t.take_due(40));
  CHECK(t.take_due(60));
  t.set_interval_ms(200);
  t.change();
  CHECK(t.wait_ms(100) == Approx(160));
}
