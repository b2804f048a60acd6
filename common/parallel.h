#pragma once
// parallel_for: split [begin, end) into contiguous chunks run on worker
// threads. The body gets half-open ranges [lo, hi). The threads are a
// process-wide pool started on first use (a call wakes them instead of
// starting threads); the calling thread runs chunks too and claims any that
// no worker has taken, so calls may nest or come from many threads at once
// (server workers) without waiting on a busy pool. With FWVR_POOL_SPIN_US
// set in the environment (microseconds; default 0), a worker out of work and
// a caller waiting for chunks that others run poll that long before they
// sleep (waking a sleeping thread can cost a share of a short call). A caller
// out of chunks polls for those still running for up to FWVR_POOL_WAIT_US
// (default 300) before it sleeps. Chunks are not guaranteed to run at the
// same time: a body must not wait for another.

#include <functional>

namespace fwvr {

// Threads used when a caller passes 0: FWVR_THREADS from the environment if
// set (>= 1), else std::thread::hardware_concurrency().
int default_thread_count();

// Runs body(lo, hi) over chunks of [begin, end). `threads` <= 0 means
// default_thread_count(); with one thread (or a range shorter than
// min_chunk) everything runs on the calling thread. Exceptions thrown by a
// body are rethrown on the calling thread after all chunks end.
void parallel_for(int begin, int end, const std::function<void(int lo, int hi)>& body,
                  int threads = 0, int min_chunk = 1);

// Wakes up to threads - 1 pool workers (threads <= 0: default_thread_count())
// ahead of a parallel_for the caller is about to make, so that an idle
// core's wake-up overlaps the caller's serial setup; a woken worker polls
// for the next call for a while (see parallel.cpp), then sleeps again. A
// no-op unless FWVR_POOL_SPIN_US > 0.
void parallel_prewake(int threads = 0);

}  // namespace fwvr
