#include "client/viewer/request_throttle.h"

#include <algorithm>

namespace fwvr {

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
