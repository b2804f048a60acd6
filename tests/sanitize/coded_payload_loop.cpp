// Random and mutated coded payloads through the band decoder's raw-buffer
// entry (client/band_decoder.h: decode_coded_buffer), built with
// AddressSanitizer and UBSan by tests/CMakeLists.txt and run by ctest: any
// out-of-bounds access, overflow or leak aborts the run; fwvr::Error is the
// only outcome allowed besides a clean decode. Argument: the number of
// buffers (default 3000). The seeds are fixed, so a failure reproduces.

#include <cstdio>
#include <cstdlib>
#include <random>
#include <vector>

#include "client/band_decoder.h"
#include "common/coding/coded_layout.h"
#include "common/coding/detail_prediction.h"
#include "common/coding/range_coder.h"
#include "common/error.h"

using namespace fwvr;

int main(int argc, char** argv) {
  const int count = argc > 1 ? std::atoi(argv[1]) : 3000;
  std::mt19937 rng(2026);
  // Valid layouts of every wavelet and a few sizes, as a base to mutate.
  std::vector<std::vector<uint8_t>> headers;
  std::vector<uint64_t> totals;
  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97})
    for (int M : {16, 32, 64}) {
      const int J = std::min(2, max_levels(w, M));
      if (J < 1) continue;
      coding::CodedLayout l;
      l.wavelet = w;
      l.size = M;
      l.levels = J;
      l.finest_level = 1 + static_cast<int>(rng() % (J + 1));
      l.planes = static_cast<int>(rng() % 20);
      l.delta = 0.01f;
      l.image_range = 1.f;
      l.lazy_refinement = (rng() & 1) != 0;
      l.zero_block = (rng() & 1) != 0;
      l.packed_refinement = l.lazy_refinement && (rng() & 1) != 0;
      l.one_estimator = (rng() & 1) != 0;
      l.detail_prediction = coding::has_detail_prediction(w) && (rng() & 1) != 0;
      // Spatial levels of A_J where its side allows them (a top band of >= 2).
      l.spatial_levels = static_cast<int>(rng() % 3);
      while (l.spatial_levels > 0 && (M >> (J + l.spatial_levels)) < 2) --l.spatial_levels;
      l.bands = coding::coded_band_order(M, J, l.finest_level, l.spatial_levels);
      for (auto& b : l.bands) b.step = 0.001f * static_cast<float>(1 + rng() % 100);
      headers.push_back(coding::serialise_layout(l));
      totals.push_back(l.total_steps());
    }
  int decoded = 0, refused = 0;
  for (int t = 0; t < count; ++t) {
    const size_t h = rng() % headers.size();
    std::vector<uint8_t> buf = headers[h];
    const int mode = t % 4;
    if (mode == 1) buf[rng() % buf.size()] ^= static_cast<uint8_t>(1u << (rng() % 8));  // flip a header bit
    if (mode == 2) buf.resize(rng() % (buf.size() + 1));                                  // cut the header
    const uint64_t steps = mode == 3 ? rng() : rng() % (totals[h] + 2);
    for (int i = 0; i < 8; ++i) buf.push_back(static_cast<uint8_t>(steps >> (8 * i)));
    const size_t n = rng() % 4000;
    for (size_t i = 0; i < n; ++i) buf.push_back(static_cast<uint8_t>(rng()));
    try {
      decode_coded_buffer(buf);
      ++decoded;
    } catch (const Error&) {
      ++refused;
    }
  }
  std::printf("%d buffers: %d decoded, %d refused with fwvr::Error\n", count, decoded, refused);
  return 0;
}
