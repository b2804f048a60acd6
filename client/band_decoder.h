#pragma once
// Band decoder (client side): the incremental decoder of a coded view
// (server/band_encoder.h, docs/coding.md). A resumable state machine: bytes
// of the view's stream arrive in order, each packet saying how many schedule
// steps its bytes make decodable; the decoder runs exactly those steps and
// waits for more. refine() then hands the change of every band since the last
// refine() to the reconstruction, in the Fourier domain:
//   change = r2c(c' - c'_last)   (an L x L half array, common/half_spectrum.h),
// c' being the decoder's current coefficient estimate (u' step_b, u' the
// midpoint of what the bits so far allow). The FWR is linear, so adding the
// changes into the nonpyramidal accumulator gives the same picture as adding
// the current bands once.
//
// Errors: every input is untrusted. A bad layout, a gap in the byte offsets,
// a step count beyond the schedule, a packet that claims more steps than its
// bytes hold, or more bytes than any stream of the layout can have (16 M^2 +
// 1024) throws fwvr::Error ("coded view: ..."); after that the decoder stays
// failed (every later feed() throws). Memory is fixed by the layout (about 10
// bytes per coefficient, M <= coding::kMaxCodedSize) plus the bytes held.

#include <cstdint>
#include <functional>
#include <map>
#include <span>
#include <vector>

#include "common/coding/bitplane_coder.h"
#include "common/coding/coded_layout.h"
#include "common/fft.h"
#include "common/half_spectrum.h"

namespace fwvr {

class ProgressiveImage;

class BandDecoder {
 public:
  // Validates the layout (coding::validate_layout).
  explicit BandDecoder(const coding::CodedLayout& layout);
  BandDecoder(const BandDecoder&) = delete;
  BandDecoder& operator=(const BandDecoder&) = delete;

  const coding::CodedLayout& layout() const { return layout_; }

  // Bytes [offset, offset + bytes.size()) of the stream. offset <= bytes_held()
  // (bytes already held are skipped; a gap is an error). Then decodes up to
  // `steps` schedule steps in total (a count below steps_decoded() decodes
  // nothing; above total_steps() is an error).
  void feed(uint64_t offset, std::span<const uint8_t> bytes, uint64_t steps);

  uint64_t bytes_held() const { return decoder_.bytes_held(); }
  uint64_t steps_decoded() const { return coder_.steps_done(); }
  uint64_t total_steps() const { return coder_.total_steps(); }
  bool finished() const { return coder_.finished(); }

  // Current estimate of band b's spatial coefficients (coefficient units),
  // row-major L x L, b in layout().bands order (with spatial levels K > 0,
  // bands 0..3K are A_J's spatial DWT bands, common/coding/spatial_dwt.h).
  std::vector<float> coefficients(int band) const;

  // Calls sink(level, kind, change) for every band that changed since the
  // last refine() and returns their number (A_J once, however many of its
  // spatial bands changed).
  int refine(const std::function<void(int level, BandKind kind, const HalfSpectrum& change)>& sink);
  // The same into a progressive image of this view's M and J (ProgressiveImage::add_change).
  int refine(ProgressiveImage& image);

 private:
  void current(int band, float* out) const;
  // A_J's current estimate (L_J^2, row-major): band 0, or the inverse spatial DWT of its K levels.
  void current_approximation(float* out) const;
  // refine() of a layout with detail prediction (common/coding/detail_prediction.h).
  template <class SendChange>
  int refine_predicted(SendChange& send_change);
  const FftPlan& r2c_plan(int L);

  coding::CodedLayout layout_;  // before coder_, which keeps a reference
  coding::RangeDecoder decoder_;
  coding::BitplaneCoder<coding::DecoderSide> coder_;
  // Per band: the estimate last handed on by refine() (with spatial levels:
  // sent_[0] is A_J's, L_J^2, and the other spatial bands' are empty).
  std::vector<std::vector<float>> sent_;
  std::map<int, FftPlan> r2c_;            // per band size
  bool failed_ = false;
  uint64_t max_bytes_ = 0;
};

// For fuzzers and the random-payload test: decodes a raw buffer
//   serialise_layout(layout) | u64 little-endian step count | stream bytes
// as one packet, then refines once into a zero accumulator. Throws
// fwvr::Error for anything malformed; never reads outside `data`.
void decode_coded_buffer(std::span<const uint8_t> data);

}  // namespace fwvr
