#pragma once
// Hand-written on purpose: tc/netem shape a whole interface and need root; this shapes one connection in-process.
// LinkShaper: emulates a slow link on one connection's outgoing bytes, so that
// ISDN (128 kbit/s) or 1 Mbit/s can be reproduced on loopback.
//
// Model (what tc tbf + netem delay do on a real interface): bytes pass a token
// bucket of `rate` bytes/s and depth `burst` bytes (full at the start), then a
// delay line of `latency`. The writer asks schedule(n, available) for each
// chunk of n <= burst bytes that became available (was queued) at `available`,
// and writes the chunk when the returned time is reached:
//   t_send  = earliest t >= max(available, previous t_send) with n tokens,
//   returns t_send + latency.
// Send times advance with the bucket, not with the time the writer woke up,
// so the latency overlaps the serialisation of the following chunks as on a
// real line: a large transfer takes bytes / rate + latency, not
// chunks x latency. rate 0 means unlimited (latency only).

#include <chrono>
#include <cstddef>

namespace fwvr {

struct LinkShape {
  double kbps = 0;          // kilobits (1000 bits) per second; 0 = unlimited
  double latency_ms = 0;    // added one-way delay
  size_t burst_bytes = 0;   // 0: max(1500, 2 ms of rate)
  bool active() const { return kbps > 0 || latency_ms > 0; }
};

// Throws fwvr::Error unless the rate is finite and >= 0 and the latency in
// [0, 60000] ms (what LinkShaper's constructor requires).
void check_link_shape(const LinkShape& shape);

class LinkShaper {
 public:
  using Clock = std::chrono::steady_clock;

  explicit LinkShaper(const LinkShape& shape, Clock::time_point start = Clock::now());

  // Largest chunk the writer should pass to schedule().
  size_t chunk_bytes() const { return burst_; }
  // Time at which `bytes` (<= chunk_bytes()) that became available at
  // `available` may be written to the socket.
  Clock::time_point schedule(size_t bytes, Clock::time_point available);

 private:
  double rate_;                 // bytes per second, 0 = unlimited
  Clock::duration latency_;
  size_t burst_;
  double tokens_;
  Clock::time_point last_;      // time of the last send (tokens_ valid then)
};

}  // namespace fwvr
