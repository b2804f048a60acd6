#pragma once
// Band encoder (server side): the embedded, rate-scalable coding of one
// view's wavelet bands (docs/coding.md).
//
//   bands (Fourier half arrays from the FWD)
//     -> spatial coefficients c = c2r(X) / L^2 per band (the projection's
//        periodic DWT, the paper's Theorem 1); A_J's then K more levels of a
//        spatial CDF 9/7 DWT (common/coding/spatial_dwt.h, coding only)
//     -> u = c / step_b, step_b = delta / sqrt(gain_b) (common/coding/coded_layout.h),
//        deadzone quantiser q = floor(|u|)
//     -> bit-plane coding, one adaptive binary range coder for the whole view
//        (common/coding/bitplane_coder.h), coarse bands first at equal planes.
//
// The stream of a view is deterministic: it depends only on the bands and on
// (final_psnr_db, finest_level, lazy_refinement, zero_block,
// packed_refinement, one_estimator, spatial_levels), never on the budget, the target or
// start_byte, which only choose which prefix is produced and how it is cut
// into packets. So a client that holds bytes [0, n) of a view can be sent
// bytes [n, ...) of a later request for the same view (cache resume).
//
// Packets. Each packet is the byte range [offset, offset + length) of the
// stream with `steps`: the number of schedule steps a decoder can run once it
// holds bytes [0, offset + length). Packets end on step boundaries (no byte
// of a partly decodable step is sent, except when one step alone needs more
// than max_payload bytes); there is no flush except at the end of the whole
// stream, so a prefix costs nothing beyond its steps.
//
// Distortion. The encoder tracks the decoder's estimate of every coefficient,
// so it knows, after each step, the squared image error of the coefficients,
//   mse = delta^2 / M^2 sum_b sum_n (u - u')^2   (image units^2 per pixel),
// exact for an orthogonal wavelet (haar) and an estimate for the
// biorthogonal ones (cdf97, spline2), measured against the unquantised
// bands in tests/server/band_encoder_test.cpp. psnr_db = 20 log10(range /
// sqrt(mse)) with range = layout.image_range, estimated from the level-J
// approximation as (max a_J - min a_J) / 2^J (a constant approximation
// coefficient a synthesises to the constant image a / 2^J).

#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "common/coding/coded_layout.h"
#include "common/wavelet_bands.h"
#include "common/wavelet_filters.h"

namespace fwvr {

struct CodingOptions {
  // Sets the image step of the whole stream: delta = range 10^(-final/20) sqrt(12)
  // (uniform quantisation noise delta / sqrt(12) per pixel). Part of the
  // stream's identity (the same value gives the same bytes).
  double final_psnr_db = 80;
  // Finest detail level coded, 1..J+1 (J + 1: the approximation only); the
  // viewport rule's finest_level (server/view_plan.h). Part of the stream's identity.
  int finest_level = 1;
  // Rate control (0 = none): at most byte_budget bytes from start_byte on,
  // and no packet after the first one whose estimated PSNR reaches target_psnr_db.
  uint64_t byte_budget = 0;
  double target_psnr_db = 0;
  // The client already holds bytes [0, start_byte): packets start there.
  uint64_t start_byte = 0;
  // Later refinement bits raw ("lazy", layout "FWC2"; common/coding/bitplane_coder.h):
  // cheaper to code, at a byte cost given in docs/coding.md. Part of the stream's identity.
  bool lazy_refinement = true;
  // Zero-block cleanup (layout option bit 1; common/coding/bitplane_coder.h):
  // "nothing new in this block" as one symbol, then 4 x 4 quadrants. Part of
  // the stream's identity.
  bool zero_block = true;
  // Packed refinement (layout option bit 2, only with lazy_refinement): a
  // block's later refinement bits after its first ones, 8 to a raw symbol.
  // Part of the stream's identity.
  bool packed_refinement = true;
  // One estimator per context (layout option bit 3; common/coding/range_coder.h,
  // SingleBit): half the model update. Part of the stream's identity.
  bool one_estimator = true;
  // Detail prediction (layout option bit 4; common/coding/detail_prediction.h):
  // the coded details less their prediction from the level's approximation,
  // on Haar views (the S+P transform's predict step; protocol v7) and on
  // spline2 views (v8); cdf97 has none. Part of the stream's identity.
  bool haar_prediction = true;
  bool spline2_prediction = true;
  // Whether a view of `wavelet` travels predicted under these options.
  bool predicts(Wavelet wavelet) const {
    return (wavelet == Wavelet::kHaar && haar_prediction) || (wavelet == Wavelet::kSpline2 && spline2_prediction);
  }
  // K: A_J is coded as K more levels of a spatial CDF 9/7 DWT
  // (common/coding/spatial_dwt.h), fewer where the top band would fall below
  // 4 x 4 (M = 256, J = 3: K = 2, an 8 x 8 top band); 0..coding::kMaxSpatialLevels.
  // Part of the stream's identity.
  int spatial_levels = 2;
  // Largest packet payload in bytes (>= 16; frames must stay small, docs/protocol.md).
  size_t max_payload = 600;
  // Prefix coding (0 = none; only without byte_budget and target_psnr_db):
  // code until at least this many bytes of the stream are final, and return
  // only the packets the whole stream has there (every packet a full
  // max_payload rule apart, none cut at the prefix's end), so that the
  // packets, their bytes and PSNRs are the whole stream's first ones. What a
  // budgeted request needs of a stream the session may resume later.
  uint64_t code_bytes = 0;
};

struct CodedPacket {
  uint64_t offset = 0;   // first byte, in the view's stream
  uint32_t length = 0;   // bytes
  uint64_t steps = 0;    // schedule steps decodable with bytes [0, offset + length)
  float psnr_db = 0;     // estimated PSNR after those steps, dB (see above)
};

// After `steps` schedule steps a decoder has read exactly `bytes` bytes and
// the encoder's error sum is `error` = sum_b sum_n (u - u')^2 (units of the
// quantiser step squared; the uncoded bands' energy included). Its PSNR is
// EncodedView::psnr_db(mark): a log10 per mark costs 3 % of an encode, and
// only the packets' marks need it. One mark per distinct byte count.
struct RateMark {
  uint64_t bytes = 0;
  uint64_t steps = 0;
  double error = 0;
};

// An error sum as the estimated PSNR of the header:
//   psnr_db = 10 log10(range^2 / mse), mse = mse_per_unit max(error, 0),
// mse_per_unit = delta^2 / M^2 (image units^2 per pixel and unit of error);
// 999 dB for mse = 0 (and at most 999), -999 for range <= 0.
struct PsnrScale {
  double range = 0;         // image units (EncodedView::layout.image_range before rounding to float)
  double mse_per_unit = 0;  // image units^2
  double operator()(double error) const;
};

struct EncodedView {
  coding::CodedLayout layout;
  std::vector<uint8_t> stream;       // bytes [0, stream.size()) of the view's stream
  bool complete = false;             // stream is all of it (the last 4 bytes are the flush)
  std::vector<CodedPacket> packets;  // cover [start_byte, end of the selected prefix)
  std::vector<RateMark> marks;       // ascending bytes, from 4 bytes / 0 steps
  PsnrScale psnr_scale;              // the marks' error sums in dB (packets carry theirs)
  double encode_ms = 0;              // time of encode_view (wall clock)

  double psnr_db(const RateMark& m) const { return psnr_scale(m.error); }

  std::span<const uint8_t> payload(const CodedPacket& p) const {
    return std::span<const uint8_t>(stream).subspan(p.offset, p.length);
  }
};

// Streamed coding: a whole stream sent while it is coded. Called from
// encode_view's coding loop each time more packets have become final, with
// the stream's final bytes so far and every packet cut so far (the same
// packets, bytes and PSNRs as the whole stream's first ones: a packet is cut
// once its bytes are final and no later step can change a mark up to its
// limit). Returns false to stop coding: encode_view then returns at once,
// with complete = false, the packets streamed and the final bytes.
// layout is the view's (complete: planes known), as EncodedView.layout.
using PacketSink = std::function<bool(const coding::CodedLayout& layout, std::span<const uint8_t> bytes,
                                      std::span<const CodedPacket> packets)>;

// Throws fwvr::Error for bands that do not fit the bank (sizes, J), a non-finite
// coefficient, options out of range (finest_level, final_psnr_db not in
// (0, 200], max_payload < 16, start_byte beyond the stream), or a sink with
// a budget, target, prefix (code_bytes) or start byte. One encode either
// way: with a sink the stream's bytes and packets are those without.
EncodedView encode_view(const WaveletBands& bands, const FilterBank& bank, const CodingOptions& options,
                        const PacketSink& sink = {});

}  // namespace fwvr
