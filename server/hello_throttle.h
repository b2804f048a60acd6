#pragma once
// HelloThrottle: failed hellos (a wrong or missing token) slow down per
// client address, so guessing a server's --token costs time.
//
// After f failures from an address with no success since, every hello from
// that address waits
//     delay(f) = 0 for f = 0,  min(max_delay, initial_delay * 2^(f - 1)) for f >= 1
// before the session checks it (server/session.cpp), right or wrong: a fast
// answer must not tell a guesser that it guessed right. With the session
// cap per address (StreamServerOptions::max_sessions_per_address, P) a
// guesser from one address gets at most P / max_delay tries per second once
// the cap is reached (32 / 10 s = 3.2 per second with the defaults).
//
// Decay: a success from the address forgets it; so does forget_after with no
// failure. Memory: at most max_addresses entries (~100 bytes each); a new
// address in a full table replaces the one whose last failure is oldest.
// (Many addresses, e.g. an IPv6 /64, can flush the table; the per-address
// cap is no defence there either: that is a firewall's job.)
//
// Thread-safe (one mutex; the io threads of a server share one throttle).
// Time is passed in, so tests need no sleeps.

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <mutex>
#include <string>
#include <unordered_map>

namespace fwvr {

struct HelloThrottleOptions {
  double initial_delay_s = 0.1;   // delay after the first failure
  double max_delay_s = 10;        // cap of the doubling (reached after 8 failures)
  double forget_after_s = 600;    // an address without a failure for this long starts afresh
  size_t max_addresses = 4096;    // entries kept
};

class HelloThrottle {
 public:
  using Clock = std::chrono::steady_clock;

  // Throws fwvr::Error unless 0 <= initial <= max, forget_after > 0, max_addresses >= 1.
  explicit HelloThrottle(HelloThrottleOptions options);

  // How long a hello from `address` arriving at `now` waits (delay(f) above).
  Clock::duration delay(const std::string& address, Clock::time_point now);
  // A hello from `address` had a wrong token.
  void failed(const std::string& address, Clock::time_point now);
  // A hello from `address` had the right token: the address is forgotten.
  void succeeded(const std::string& address);
  size_t size() const;

 private:
  struct Entry {
    uint32_t failures = 0;
    Clock::time_point last_failure;
  };
  HelloThrottleOptions options_;
  Clock::duration forget_after_;
  mutable std::mutex mutex_;
  std::unordered_map<std::string, Entry> table_;
};

}  // namespace fwvr
