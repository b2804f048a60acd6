#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <stdexcept>
#include <thread>
#include <vector>

#include "common/parallel.h"

using namespace fwvr;

TEST_CASE("parallel_for runs every index once, in contiguous chunks", "[parallel]") {
  for (int threads : {1, 2, 3, 7}) {
    for (int n : {0, 1, 5, 100}) {
      INFO("threads " << threads << " n " << n);
      std::vector<std::atomic<int>> hits(n + 10);
      std::atomic<int> calls{0};
      parallel_for(10, 10 + n, [&](int lo, int hi) {
        ++calls;
        for (int i = lo; i < hi; ++i) ++hits[i];
      }, threads);
      int wrong = 0;
      for (int i = 0; i < n + 10; ++i) wrong += hits[i] != (i >= 10 ? 1 : 0);
      CHECK(wrong == 0);
      CHECK(calls <= std::max(1, std::min(threads, n)));
    }
  }
}

TEST_CASE("parallel_for rethrows a body's exception on the caller", "[parallel]") {
  std::atomic<int> ran{0};
  CHECK_THROWS_AS(parallel_for(0, 8, [&](int lo, int) {
    ++ran;
    if (lo == 4) throw std::runtime_error("chunk");
  }, 4), std::runtime_error);
  CHECK(ran == 4);  // the other chunks still ran to their end
  // The pool is usable afterwards.
  std::atomic<int> sum{0};
  parallel_for(0, 100, [&](int lo, int hi) { sum += hi - lo; }, 3);
  CHECK(sum == 100);
}

TEST_CASE("parallel_for calls may nest and come from many threads at once", "[parallel]") {
  // Nested: each outer chunk runs an inner parallel_for; with the pool busy
  // the callers claim the inner chunks themselves (no deadlock).
  std::atomic<long> total{0};
  parallel_for(0, 6, [&](int lo, int hi) {
    for (int o = lo; o < hi; ++o)
      parallel_for(0, 50, [&](int a, int b) { total += b - a; }, 3);
  }, 6);
  CHECK(total == 300);
  // Concurrent callers (as server sessions): counted after join (Catch2
  // assertions are not thread-safe).
  std::atomic<long> sum{0};
  std::vector<std::thread> callers;
  for (int t = 0; t < 4; ++t)
    callers.emplace_back([&] {
      for (int r = 0; r < 200; ++r) parallel_for(0, 64, [&](int lo, int hi) { sum += hi - lo; }, 2 + r % 3);
    });
  for (auto& c : callers) c.join();
  CHECK(sum == 4L * 200 * 64);
}

TEST_CASE("parallel_for works in a forked child of a process that used the pool", "[parallel]") {
  std::atomic<int> sum{0};
  parallel_for(0, 16, [&](int lo, int hi) { sum += hi - lo; }, 3);  // the pool exists now
  REQUIRE(sum == 16);
  const pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    // The child has none of the parent's workers: its calls must still
    // finish every chunk (the caller claims what no worker takes). The
    // fresh pool a child starts from also guards against a pool lock held
    // by a worker at the fork, which this test cannot provoke.
    std::atomic<int> child_sum{0};
    parallel_for(0, 100, [&](int lo, int hi) { child_sum += hi - lo; }, 4);
    ::_exit(child_sum == 100 ? 0 : 1);
  }
  int status = 0;
  REQUIRE(::waitpid(pid, &status, 0) == pid);
  CHECK(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
}

TEST_CASE("parallel_prewake before, between and without calls changes no result", "[parallel]") {
  // A prewake only queues tickets of a call with no chunks: whoever takes
  // one runs nothing; every later call still runs each index once.
  for (int threads : {0, 1, 2, 3, 7}) {
    parallel_prewake(threads);
    std::vector<std::atomic<int>> hits(200);
    parallel_for(0, 200, [&](int lo, int hi) {
      for (int i = lo; i < hi; ++i) ++hits[i];
    }, threads);
    parallel_prewake(threads);  // nothing follows: the workers go back to sleep
    int wrong = 0;
    for (auto& h : hits) wrong += h != 1;
    INFO("threads " << threads);
    CHECK(wrong == 0);
  }
}
