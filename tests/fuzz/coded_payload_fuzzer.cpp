// libFuzzer harness: the client's band decoder of coded views
// (client/band_decoder.h), through its raw-buffer entry decode_coded_buffer:
//   serialise_layout(layout) | u64 little-endian step count | stream bytes,
// decoded as one packet and refined once into the nonpyramidal
// reconstruction. fwvr::Error is the only failure allowed. Seeds are real
// streams of the server's encoder (tests/fuzz/make_seeds.cpp), cut after
// one of their packets.

#include <cstddef>
#include <cstdint>
#include <span>

#include "client/band_decoder.h"
#include "common/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    fwvr::decode_coded_buffer(std::span<const uint8_t>(data, size));
  } catch (const fwvr::Error&) {
  }
  return 0;
}
