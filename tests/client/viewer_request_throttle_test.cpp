// Request throttle: at most one request per interval, the last change never
// lost, and an out-of-band send resets the slot.

#include <catch2/catch.hpp>

#include <utility>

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

TEST_CASE("drag rule: one interacting request in flight, a settled one is superseded, a stall unblocks", "[viewer]") {
  const double stall = 2000;
  // Interacting view still streaming: wait, however often the mouse moves.
  CHECK_FALSE(interacting_request_may_go(true, true, 100, 0, stall));
  CHECK_FALSE(interacting_request_may_go(true, true, 2000, 0, stall));
  // Its approximation has arrived (the interacting view is complete).
  CHECK(interacting_request_may_go(true, false, 100, 0, stall));
  // A settled view in flight is superseded at once.
  CHECK(interacting_request_may_go(false, true, 1, 0, stall));
  // No answer for longer than the stall time: go on.
  CHECK(interacting_request_may_go(true, true, 2000.5, 0, stall));

  // A 3 s drag, a move every 100 ms, each interacting view complete 149 ms
  // after its request (2.4 kB at 128 kbit/s), a newer request superseding
  // the view in flight (its image is never shown). With the rule a request
  // goes out as soon as the previous view is complete: every 149 ms, 21
  // requests, 20 shown by 3 s (the bench: 21 and 20). Without it, one per
  // move, each superseded before it completes: 30 requests, none shown.
  const auto drag = [&](bool rule) {
    RequestThrottle t(50);
    double last_sent = -1e9, done_at = 0;
    bool in_flight = false;
    int sent = 0, shown = 0;
    for (int ms = 0; ms < 3000; ++ms) {
      if (ms % 100 == 0) t.change();
      if (in_flight && ms >= done_at) {
        in_flight = false;
        ++shown;
      }
      const bool may = !rule || interacting_request_may_go(sent > 0, in_flight, ms, last_sent, stall);
      if (may && t.take_due(ms)) {
        last_sent = ms;
        done_at = ms + 149;
        in_flight = true;
        ++sent;
      }
    }
    return std::pair<int, int>(sent, shown);
  };
  CHECK(drag(true) == std::pair<int, int>(21, 20));
  CHECK(drag(false) == std::pair<int, int>(30, 0));
}
