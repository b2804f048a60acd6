#pragma once
// Wall-clock milliseconds on the steady clock: the one helper behind every
// "*_ms" timing of the library, the programs and the benchmarks.

#include <chrono>

namespace fwvr {

using SteadyClock = std::chrono::steady_clock;

// Milliseconds of a duration, as a double.
template <class Rep, class Period>
double to_ms(std::chrono::duration<Rep, Period> d) {
  return std::chrono::duration<double, std::milli>(d).count();
}

// Milliseconds from `a` to `b`.
inline double ms_between(SteadyClock::time_point a, SteadyClock::time_point b) { return to_ms(b - a); }

// Milliseconds from `t0` to now.
inline double ms_since(SteadyClock::time_point t0) { return to_ms(SteadyClock::now() - t0); }

}  // namespace fwvr
