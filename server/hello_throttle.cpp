#include "server/hello_throttle.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"

namespace fwvr {

namespace {

HelloThrottle::Clock::duration seconds(double s) {
  return std::chrono::duration_cast<HelloThrottle::Clock::duration>(std::chrono::duration<double>(s));
}

}  // namespace

HelloThrottle::HelloThrottle(HelloThrottleOptions options) : options_(options) {
  require(std::isfinite(options_.initial_delay_s) && std::isfinite(options_.max_delay_s) &&
              options_.initial_delay_s >= 0 && options_.max_delay_s >= options_.initial_delay_s,
          "failed-hello delays must satisfy 0 <= initial <= max");
  require(std::isfinite(options_.forget_after_s) && options_.forget_after_s > 0,
          "failed-hello forget time must be positive");
  require(options_.max_addresses >= 1, "the failed-hello table needs at least one entry");
  forget_after_ = seconds(options_.forget_after_s);
}

HelloThrottle::Clock::duration HelloThrottle::delay(const std::string& address, Clock::time_point now) {
  std::lock_guard lock(mutex_);
  const auto it = table_.find(address);
  if (it == table_.end()) return Clock::duration::zero();
  if (now - it->second.last_failure >= forget_after_) {
    table_.erase(it);
    return Clock::duration::zero();
  }
  // initial * 2^(f - 1), the exponent held below 64 so the double stays finite.
  const double d = options_.initial_delay_s * std::ldexp(1.0, static_cast<int>(std::min<uint32_t>(it->second.failures, 64) - 1));
  return seconds(std::min(d, options_.max_delay_s));
}

void HelloThrottle::failed(const std::string& address, Clock::time_point now) {
  std::lock_guard lock(mutex_);
  auto it = table_.find(address);
  if (it == table_.end()) {
    if (table_.size() >= options_.max_addresses) {
      // Full: drop the stalest entry (O(n), only when a new address fails).
      const auto stalest = std::min_element(table_.begin(), table_.end(), [](const auto& a, const auto& b) {
        return a.second.last_failure < b.second.last_failure;
      });
      table_.erase(stalest);
    }
    it = table_.emplace(address, Entry{}).first;
  } else if (now - it->second.last_failure >= forget_after_) {
    it->second.failures = 0;
  }
  it->second.failures = std::min<uint32_t>(it->second.failures + 1, 1u << 20);
  it->second.last_failure = now;
}

void HelloThrottle::succeeded(const std::string& address) {
  std::lock_guard lock(mutex_);
  table_.erase(address);
}

size_t HelloThrottle::size() const {
  std::lock_guard lock(mutex_);
  return table_.size();
}

}  // namespace fwvr
