#include "common/parallel.h"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <atomic>
#include <chrono>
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

using Clock = std::chrono::steady_clock;

// How long a thread that has run out of work polls before it sleeps: a
// pool worker for the next call's tickets, a caller for its chunks still
// running elsewhere. A sleeping thread on this VM started 8-20 us (median)
// and up to milliseconds (the slowest tenth) after the futex wake in a
// microbenchmark under load, against a 0.5-1.3 ms two-thread view of the
// short kernels. OpenMP runtimes poll the same way before blocking
// (libgomp: GOMP_SPINCOUNT). Off by default: with another process on the
// second core (load 3.5-5, 12 windows per case of
// fwvr-gather-profile-bench --alternate, interleaved) 200 us of polling
// made two-thread views at 256^3 -> 512^2 slower, ratio over one thread
// nearest 0.79x (median; without 0.97x), linear 0.85x (1.00x), cubic 0.91x
// (0.98x), kb6 0.94x (0.99x): the poller takes time slices from threads
// with work. Untested on a quiet VM, where it may help.
// FWVR_POOL_SPIN_US from the environment sets it (e.g. 200).
constexpr int kDefaultSpinUs = 0;

Clock::duration spin_time() {
  static const Clock::duration t = [] {
    int us = kDefaultSpinUs;
    if (const char* env = std::getenv("FWVR_POOL_SPIN_US")) us = std::clamp(std::atoi(env), 0, 100000);
    return std::chrono::duration_cast<Clock::duration>(std::chrono::microseconds(us));
  }();
  return t;
}

// How long a caller that has run out of chunks polls for the chunks still
// running on other threads before it sleeps on the job's condition
// variable. Unlike an idle worker's polling this waits for work that is
// already running, so it is bounded by the last chunk's remainder (a
// fraction of a unit of the slice walk: 30 and 55 us of CPU for cubic and
// kb6 at 256^3 -> 512^2), not by the gap between calls. Sleeping costs
// more here: the worker's futex wake takes 20-30 us in the syscall on this
// VM (median; a 2-vCPU KVM guest), the sleeper resumes 16-80 us later and,
// when the host has given its idle vCPU away, milliseconds later (0.1-2.8
// ms at the end of two-thread 256^3 -> 512^2 cubic views, instrumented).
// FWVR_POOL_WAIT_US sets it (0: sleep at once, the behaviour before); at
// least spin_time().
constexpr int kDefaultWaitUs = 300;

Clock::duration wait_time() {
  static const Clock::duration t = [] {
    int us = kDefaultWaitUs;
    if (const char* env = std::getenv("FWVR_POOL_WAIT_US")) us = std::clamp(std::atoi(env), 0, 100000);
    return std::max(spin_time(), std::chrono::duration_cast<Clock::duration>(std::chrono::microseconds(us)));
  }();
  return t;
}

// Polls ready() (with a pause between reads) until it holds or `deadline`
// passes; returns ready()'s last value.
template <class Ready>
bool spin_until(const Ready& ready, Clock::time_point deadline) {
  for (;;) {
    for (int i = 0; i < 64; ++i) {
      if (ready()) return true;
      __builtin_ia32_pause();
    }
    if (Clock::now() >= deadline) return ready();
  }
}

// The caller's wait for chunks running elsewhere: polls ready() until it
// holds or `deadline` passes, yielding its CPU between reads, so that a
// worker the scheduler queued on the caller's own CPU (below) can run
// meanwhile instead of waiting for the poll to end; returns ready()'s last
// value. With nothing else runnable there, sched_yield returns at once.
template <class Ready>
bool yield_until(const Ready& ready, Clock::time_point deadline) {
  for (;;) {
    if (ready()) return true;
    if (Clock::now() >= deadline) return ready();
    sched_yield();
  }
}

// One parallel_for call: `chunks` chunks claimed from `next` by whoever runs
// them (the caller and any pool worker that picks up one of its tickets).
struct Job {
  const std::function<void(int, int)>* body = nullptr;
  int begin = 0, n = 0, chunks = 0;
  int caller_cpu = -1;  // sched_getcpu() of the caller when it submitted
  std::atomic<int> next{0};
  std::vector<std::exception_ptr> errors;
  std::mutex mu;
  std::condition_variable finished;
  std::atomic<int> done{0};  // changed under mu; read without it by a polling caller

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
    if (done.fetch_add(1, std::memory_order_release) + 1 == chunks) finished.notify_one();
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
    queued_.store(static_cast<int>(queue_.size()), std::memory_order_release);
    // A polling worker checks the queue before it sleeps: wake sleepers
    // only for the tickets beyond those (a wake costs the waker a syscall).
    const int sleepers = tickets - polling_;
    if (sleepers == 1) wake_.notify_one();
    else if (sleepers > 1) wake_.notify_all();
  }

 private:
  static constexpr int kMaxWorkers = 256;

  static std::atomic<Pool*>& current() {
    static std::atomic<Pool*> pool{nullptr};
    return pool;
  }

  // A worker woken by a caller often lands on the caller's CPU: the
  // kernel places a woken thread beside its waker when it finds no idle
  // CPU, e.g. while a process at nice 10 runs on the other core of this
  // 2-vCPU VM. There the two only take turns (one-thread speed, measured:
  // fwvr-gather-profile-bench's one_cpu column was 1 in every window then).
  // So a worker that finds itself on its job's caller's CPU moves off it for
  // the chunk (an affinity mask without that CPU: the kernel migrates it at
  // once, and on the other core it outweighs a niced process), then takes
  // back the mask it had. Three system calls, only in that case.
  void work() {
    for (;;) {
      std::shared_ptr<Job> job;
      const Clock::time_point deadline = Clock::now() + spin_time();
      {
        std::unique_lock<std::mutex> lock(mu_);
        while (queue_.empty()) {
          // At most one polling worker per core besides the caller's: more
          // would only take time from threads with work.
          if (Clock::now() < deadline && polling_ < max_polling_) {
            ++polling_;
            lock.unlock();
            spin_until([this] { return queued_.load(std::memory_order_acquire) > 0; }, deadline);
            lock.lock();
            --polling_;
          } else {
            wake_.wait(lock);
          }
        }
        job = std::move(queue_.front());
        queue_.pop_front();
        queued_.store(static_cast<int>(queue_.size()), std::memory_order_release);
      }
      bool moved = false;
      cpu_set_t own;
      const int here = sched_getcpu();
      if (here >= 0 && here < CPU_SETSIZE && here == job->caller_cpu &&
          job->next.load(std::memory_order_relaxed) < job->chunks && sched_getaffinity(0, sizeof own, &own) == 0 &&
          CPU_COUNT(&own) > 1 && CPU_ISSET(here, &own)) {
        cpu_set_t away = own;
        CPU_CLR(here, &away);
        moved = sched_setaffinity(0, sizeof away, &away) == 0;
      }
      job->run_one();
      if (moved) sched_setaffinity(0, sizeof own, &own);
    }
  }

  std::mutex mu_;
  std::condition_variable wake_;
  std::deque<std::shared_ptr<Job>> queue_;
  std::atomic<int> queued_{0};  // queue_.size(), written under mu_, polled without it
  int polling_ = 0;             // workers polling queued_ (under mu_)
  const int max_polling_ = std::max(1, static_cast<int>(std::thread::hardware_concurrency()) - 1);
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
  job->caller_cpu = sched_getcpu();
  Pool::instance().submit(job, threads - 1);
  while (job->run_one()) {
  }
  const auto all_done = [&] { return job->done.load(std::memory_order_acquire) == job->chunks; };
  if (wait_time() == Clock::duration::zero() || !yield_until(all_done, Clock::now() + wait_time())) {
    std::unique_lock<std::mutex> lock(job->mu);
    job->finished.wait(lock, all_done);
  }
  for (auto& e : job->errors)
    if (e) std::rethrow_exception(e);
}

void parallel_prewake(int threads) {
  if (threads <= 0) threads = default_thread_count();
  if (threads <= 1 || spin_time() == Clock::duration::zero()) return;  // a woken worker would sleep at once
  // Tickets of a call with no chunks: a worker that takes one finds nothing
  // to run and goes straight to polling for the next call.
  Pool::instance().submit(std::make_shared<Job>(), threads - 1);
}

}  // namespace fwvr
