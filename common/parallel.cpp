#include "common/parallel.h"

#include <pthread.h>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdlib>
#include <deque>
#include <exception>
#include <memory>
#include <mutex>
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

namespace {

// One parallel_for call: `chunks` chunks claimed from `next` by whoever runs
// them (the caller and any pool worker that picks up one of its tickets).
struct Job {
  const std::function<void(int, int)>* body = nullptr;
  int begin = 0, n = 0, chunks = 0;
  std::atomic<int> next{0};
  std::vector<std::exception_ptr> errors;
  std::mutex mu;
  std::condition_variable finished;
  int done = 0;  // under mu

  // Claims and runs one chunk; false when none is left (then `body` may
  // already be gone with its caller: not touched).
  bool run_one() {
    const int t = next.fetch_add(1, std::memory_order_relaxed);
    if (t >= chunks) return false;
    const int lo = begin + static_cast<int>(static_cast<long long>(n) * t / chunks);
    const int hi = begin + static_cast<int>(static_cast<long long>(n) * (t + 1) / chunks);
    try {
      (*body)(lo, hi);
    } catch (...) {
      errors[t] = std::current_exception();
    }
    std::lock_guard<std::mutex> lock(mu);
    if (++done == chunks) finished.notify_one();
    return true;
  }
};

// Worker threads kept for the process's life, so a call costs a wake-up,
// not a thread start (~50 us here, a noticeable share of a 1 ms view).
// A call queues one ticket per chunk beyond the first; the caller claims
// chunks itself too and waits only for chunks already running elsewhere, so
// nested or concurrent calls never wait on a busy pool.
class Pool {
 public:
  static Pool& instance() {
    // Never destroyed: workers may outlive static destructors. A forked
    // child has none of the workers and maybe a lock some worker held at
    // the fork: it starts from a fresh pool (the old one is left alone).
    static const bool registered = [] {
      pthread_atfork(nullptr, nullptr, [] { current().store(nullptr); });
      return true;
    }();
    (void)registered;
    Pool* pool = current().load();
    if (!pool) {
      static std::mutex create;
      std::lock_guard<std::mutex> lock(create);
      pool = current().load();
      if (!pool) {
        pool = new Pool;
        current().store(pool);
      }
    }
    return *pool;
  }

  void submit(const std::shared_ptr<Job>& job, int tickets) {
    std::lock_guard<std::mutex> lock(mu_);
    // Grow to the largest number of helpers any call asked for, capped.
    const int want = std::min(tickets, kMaxWorkers);
    while (static_cast<int>(workers_) < want) {
      std::thread([this] { work(); }).detach();
      ++workers_;
    }
    for (int i = 0; i < tickets; ++i) queue_.push_back(job);
    if (tickets == 1) wake_.notify_one();
    else wake_.notify_all();
  }

 private:
  static constexpr int kMaxWorkers = 256;

  static std::atomic<Pool*>& current() {
    static std::atomic<Pool*> pool{nullptr};
    return pool;
  }

  void work() {
    for (;;) {
      std::shared_ptr<Job> job;
      {
        std::unique_lock<std::mutex> lock(mu_);
        wake_.wait(lock, [this] { return !queue_.empty(); });
        job = std::move(queue_.front());
        queue_.pop_front();
      }
      job->run_one();
    }
  }

  std::mutex mu_;
  std::condition_variable wake_;
  std::deque<std::shared_ptr<Job>> queue_;
  size_t workers_ = 0;
};

}  // namespace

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
  auto job = std::make_shared<Job>();
  job->body = &body;
  job->begin = begin;
  job->n = n;
  job->chunks = threads;
  job->errors.resize(threads);
  Pool::instance().submit(job, threads - 1);
  while (job->run_one()) {
  }
  {
    std::unique_lock<std::mutex> lock(job->mu);
    job->finished.wait(lock, [&] { return job->done == job->chunks; });
  }
  for (auto& e : job->errors)
    if (e) std::rethrow_exception(e);
}

}  // namespace fwvr
