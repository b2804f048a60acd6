#pragma once
// Process memory as the kernel reports it (/proc/self/status), for the tools'
// "memory held" lines and the benchmarks. 0 where /proc is unavailable.

#include <cstddef>

namespace fwvr {

size_t current_rss_bytes();  // VmRSS
size_t peak_rss_bytes();     // VmHWM

}  // namespace fwvr
