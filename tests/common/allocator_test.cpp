// configure_allocator (common/allocator.h): a view's buffers are reused from
// the heap instead of coming back from the kernel as fresh pages. Counted in
// minor page faults (getrusage), not time; each pattern runs in a forked child
// so that glibc's state before configure_allocator can be measured too.

#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <complex>
#include <cstdio>
#include <vector>

#include "common/allocator.h"

// GCC defines __SANITIZE_ADDRESS__; clang (the fuzz and sanitizer build)
// answers __has_feature(address_sanitizer).
#if defined(__SANITIZE_ADDRESS__)
#define FWVR_TEST_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define FWVR_TEST_ASAN 1
#endif
#endif
#ifndef FWVR_TEST_ASAN
#define FWVR_TEST_ASAN 0
#endif

namespace fwvr {
namespace {

// The allocations of one 512^2 slice extraction and its use: raw samples
// (513 x 257) and A_0 (512 x 257), both zeroed, the first freed before the
// second is used and freed. Returns the minor faults of views 4 ... 23.
long faults_of_views() {
  auto view = [] {
    std::vector<std::complex<float>> raw(513 * 257);
    std::vector<std::complex<float>> out(512 * 257);
    for (size_t i = 0; i < out.size(); ++i) out[i] = raw[i] + std::complex<float>(1.f, 0.f);
    raw = {};
    volatile float keep = out[out.size() / 2].real();
    (void)keep;
  };
  for (int i = 0; i < 3; ++i) view();
  rusage before{}, after{};
  getrusage(RUSAGE_SELF, &before);
  for (int i = 0; i < 20; ++i) view();
  getrusage(RUSAGE_SELF, &after);
  return after.ru_minflt - before.ru_minflt;
}

// Runs faults_of_views in a child (configured or not); its fault count, or -1.
long child_faults(bool configure) {
  int fds[2];
  if (pipe(fds) != 0) return -1;
  const pid_t pid = fork();
  if (pid == 0) {
    close(fds[0]);
    long n = -1;
    if (!configure || configure_allocator()) n = faults_of_views();
    const ssize_t w = write(fds[1], &n, sizeof n);
    _exit(w == sizeof n ? 0 : 1);
  }
  close(fds[1]);
  long n = -1;
  if (pid < 0 || read(fds[0], &n, sizeof n) != sizeof n) n = -1;
  close(fds[0]);
  int status = 0;
  if (pid > 0) waitpid(pid, &status, 0);
  return n;
}

}  // namespace

TEST_CASE("configure_allocator: repeated views take their buffers from the heap, not from fresh pages",
          "[allocator]") {
#if FWVR_TEST_ASAN
  WARN("skipped: AddressSanitizer has its own allocator (mallopt is not glibc's)");
  return;
#endif
  const long configured = child_faults(true);
  const long plain = child_faults(false);
  INFO("minor faults over 20 views: configured " << configured << ", glibc defaults " << plain);
  REQUIRE(configured >= 0);
  REQUIRE(plain >= 0);
  // 20 views x 2 MiB of buffers = 10,240 pages if every view faulted them in;
  // a few faults remain for the counters' own pages.
  CHECK(configured < 64);
}

}  // namespace fwvr
