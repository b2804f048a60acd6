#include "client/viewer/request_throttle.h"

#include <algorithm>

namespace fwvr {

bool interacting_request_may_go(bool last_sent_interacting, bool busy, double now_ms, double last_sent_ms,
                                double stall_ms) {
  return !last_sent_interacting || !busy || now_ms - last_sent_ms > stall_ms;
}

bool RequestThrottle::take_due(double now_ms) {
  if (!pending_ || now_ms - last_sent_ < interval_) return false;
  sent(now_ms);
  return true;
}

double RequestThrottle::wait_ms(double now_ms) const {
  if (!pending_) return -1;
  return std::max(0.0, last_sent_ + interval_ - now_ms);
}

void RequestThrottle::sent(double now_ms) {
  last_sent_ = now_ms;
  pending_ = false;
}

}  // namespace fwvr
