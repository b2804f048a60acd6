#pragma once
// RequestThrottle: rate limit of the interacting view requests sent while the
// user drags. At most one request per `min_interval_ms`; a change that comes
// too early is kept pending and becomes due when the interval has passed
// (trailing edge), so the last position of a drag is always requested even if
// the mouse stops between two slots. Times are milliseconds on any monotonic
// clock; the caller passes them in, which keeps this testable.

namespace fwvr {

// The drag rule on top of the throttle: one interacting request in flight.
// On a link slower than the throttle (an approximation of 2.4 kB is 149 ms
// at 128 kbit/s, the throttle's slot 50 ms) a request sent before the
// previous approximation arrived supersedes it, and nothing is shown until
// the mouse stops (bench/bandwidth_bench "interaction": 1 image in 3 s of
// drag with a request per move, 20 with this rule). A new interacting
// request may go out when the last request sent was a settled one (which it
// simply supersedes), when that view is complete or, pipelined, about to be
// (`busy` false: ViewSource::next_view_due), or when it
// has gone unanswered for `stall_ms`, so a lost reply does not block the
// drag for good.
bool interacting_request_may_go(bool last_sent_interacting, bool busy, double now_ms, double last_sent_ms,
                                double stall_ms);

class RequestThrottle {
 public:
  explicit RequestThrottle(double min_interval_ms) : interval_(min_interval_ms) {}

  void set_interval_ms(double ms) { interval_ = ms; }

  // The view changed at `now_ms`.
  void change() { pending_ = true; }
  bool pending() const { return pending_; }

  // True when a request should go out now: a change is pending and the last
  // one went out at least the interval ago. Records the send.
  bool take_due(double now_ms);
  // Milliseconds until take_due() can be true (0 when due now, a negative
  // value when nothing is pending); for the event loop's wait timeout.
  double wait_ms(double now_ms) const;
  // A request went out by another path (e.g. the settled request on
  // release): counts for the interval and drops what was pending.
  void sent(double now_ms);
  void clear() { pending_ = false; }

 private:
  double interval_;
  double last_sent_ = -1e300;
  bool pending_ = false;
};

}  // namespace fwvr
