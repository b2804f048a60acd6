#pragma once
// Process-wide malloc settings for the programs (run_program applies them
// before main's body). A view allocates and frees buffers of a few MiB (the
// slice's raw samples and A_0, the bands, the coder's planes, the images);
// with glibc's defaults each view's buffers come back from the kernel as
// fresh pages, because a freed block above the (dynamic) mmap threshold is
// unmapped and a freed heap top above the trim threshold is returned to the
// kernel. A page fault costs ~10 us on the shared VM, so a 512^2 cubic slice
// took 2.8x its warm time (fwvr-gather-profile-bench, docs/results.md,
// "Slice extraction and preprocessing").

namespace fwvr {

// Blocks below kMmapThreshold come from the heap (and are reused after a
// free); a free keeps up to kTrimThreshold of free heap top before it is
// returned. Bigger arrays (the spectrum, by HugeArray, and anything over
// 32 MiB) are mapped and unmapped as before. Returns false if glibc refused.
inline constexpr int kMmapThreshold = 32 << 20;   // glibc's largest allowed value on 64-bit
inline constexpr int kTrimThreshold = 256 << 20;  // per arena: RSS may stay this far above use
bool configure_allocator();

}  // namespace fwvr
