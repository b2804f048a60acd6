#pragma once
// A gate a worker-pool hook (StreamServerOptions::pool_hook) waits at until
// the test opens it, to hold a view's task at a known point.

#include <chrono>
#include <condition_variable>
#include <mutex>

namespace fwvr::testing {

// No time bound on the held task: a bound is a race with the test (a
// hardening case's fill of the send queue took longer than the 20 s a
// bounded gate waited at load 8, the task went on early and found room: 2
// failures in 18 runs). A test that fails before its release() opens it
// through OpenAtExit.
struct Gate {
  std::mutex m;
  std::condition_variable cv;
  bool entered = false, open = false;
  void wait_here() {
    std::unique_lock lock(m);
    entered = true;
    cv.notify_all();
    cv.wait(lock, [&] { return open; });
  }
  // True once a task waits here (false after 10 s).
  bool wait_entered() {
    std::unique_lock lock(m);
    return cv.wait_for(lock, std::chrono::seconds(10), [&] { return entered; });
  }
  void release() {
    std::lock_guard lock(m);
    open = true;
    cv.notify_all();
  }
  void reset() {  // closed again, for the next round of a test
    std::lock_guard lock(m);
    entered = open = false;
  }
};

// Opens the gate when the test's scope ends, normally or by a failed
// REQUIRE. Declared after the TestServer, so it runs first: the server's
// stop joins the pool, which would wait for the held task for ever.
struct OpenAtExit {
  Gate& gate;
  ~OpenAtExit() { gate.release(); }
};

}  // namespace fwvr::testing
