#include "common/parallel.h"

#include <algorithm>
#include <cstdlib>
#include <exception>
#include <thread>
#include <vector>

namespace fwvr {

int default_thread_count() {
  if (const char* env = std::getenv("FWVR_THREADS")) {
    const int n = std::atoi(env);
    if (n >= 1) return n;
  }
  return std::max(1u, std::thread::hardware_concurrency());
}

void parallel_for(int begin, int end, const std::function<void(int, int)>& body, int threads,
                  int min_chunk) {
  if (end <= begin) return;
  if (threads <= 0) threads = default_thread_count();
  const int n = end - begin;
  threads = std::clamp(std::min(threads, n / std::max(1, min_chunk)), 1, n);
  if (threads == 1) {
    body(begin, end);
    return;
  }
  std::vector<std::exception_ptr> errors(threads);
  std::vector<std::thread> workers;
  workers.reserve(threads - 1);
  auto run = [&](int t) {
    const int lo = begin + static_cast<int>(static_cast<long long>(n) * t / threads);
    const int hi = begin + static_cast<int>(static_cast<long long>(n) * (t + 1) / threads);
    try {
      body(lo, hi);
    } catch (...) {
      errors[t] = std::current_exception();
    }
  };
  for (int t = 1; t < threads; ++t) workers.emplace_back(run, t);
  run(0);
  for (auto& w : workers) w.join();
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
}

}  // namespace fwvr
