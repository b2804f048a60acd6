#include "server/link_shaper.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"

namespace fwvr {

void check_link_shape(const LinkShape& shape) {
  require(std::isfinite(shape.kbps) && shape.kbps >= 0, "link rate must be >= 0 kbit/s");
  require(std::isfinite(shape.latency_ms) && shape.latency_ms >= 0 && shape.latency_ms <= 60000,
          "link latency must be in [0, 60000] ms");
}

LinkShaper::LinkShaper(const LinkShape& shape, Clock::time_point start)
    : rate_(shape.kbps * 1000.0 / 8.0),
      latency_(std::chrono::duration_cast<Clock::duration>(
          std::chrono::duration<double, std::milli>(shape.latency_ms))),
      last_(start) {
  check_link_shape(shape);
  burst_ = shape.burst_bytes ? shape.burst_bytes
                             : std::max<size_t>(1500, static_cast<size_t>(rate_ * 0.002));
  if (rate_ == 0) burst_ = std::max<size_t>(burst_, 64 * 1024);
  tokens_ = static_cast<double>(burst_);
}

LinkShaper::Clock::time_point LinkShaper::schedule(size_t bytes, Clock::time_point available) {
  Clock::time_point t = std::max(available, last_);
  if (rate_ > 0) {
    const double elapsed = std::chrono::duration<double>(t - last_).count();
    tokens_ = std::min(static_cast<double>(burst_), tokens_ + elapsed * rate_);
    const double need = static_cast<double>(bytes);
    if (tokens_ < need) {
      t += std::chrono::duration_cast<Clock::duration>(
          std::chrono::duration<double>((need - tokens_) / rate_));
      tokens_ = need;
    }
    tokens_ -= need;
  }
  last_ = t;
  return t + latency_;
}

}  // namespace fwvr
