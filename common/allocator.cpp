#include "common/allocator.h"

#include <malloc.h>

namespace fwvr {

bool configure_allocator() {
  // Setting either turns glibc's dynamic threshold adjustment off, so both
  // are set.
  const bool mmap_ok = mallopt(M_MMAP_THRESHOLD, kMmapThreshold) == 1;
  const bool trim_ok = mallopt(M_TRIM_THRESHOLD, kTrimThreshold) == 1;
  return mmap_ok && trim_ok;
}

}  // namespace fwvr
