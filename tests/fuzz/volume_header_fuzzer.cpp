// libFuzzer harness: the volume readers (server/volume_io.h). The input is
// written to a temporary file whose extension FWVR_FUZZ_EXTENSION names
// (".nrrd", ".nii", ".mha": one harness per format, each with its own seed
// corpus), then read_volume() runs on it: our header checks, the payload
// checks before allocation, and ITK's ImageIO of that format. fwvr::Error is
// the only failure allowed. The file lives in $TMPDIR (default /tmp) under a
// name with the process id, so parallel fuzzers (-jobs) do not collide.
//
// ITK is not built with the sanitizers: a fault inside ITK shows only when
// it crashes (SEGV) or when it corrupts memory our instrumented code reads.

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "common/error.h"
#include "server/volume_io.h"

#ifndef FWVR_FUZZ_EXTENSION
#error "FWVR_FUZZ_EXTENSION must name the file extension, e.g. \".nrrd\""
#endif

namespace {

const std::string& temp_path() {
  static const std::string path = [] {
    const char* dir = std::getenv("TMPDIR");
    return std::string(dir && *dir ? dir : "/tmp") + "/fwvr_fuzz_volume_" + std::to_string(::getpid()) +
           FWVR_FUZZ_EXTENSION;
  }();
  return path;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string& path = temp_path();
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();
  if (size && std::fwrite(data, 1, size, f) != size) std::abort();
  std::fclose(f);
  try {
    const fwvr::Volume v = fwvr::read_volume(path);
    (void)v;
  } catch (const fwvr::Error&) {
  }
  std::remove(path.c_str());
  return 0;
}
