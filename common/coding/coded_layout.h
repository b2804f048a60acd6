#pragma once
// CodedLayout: what a client must know before the first byte of a coded view
// (docs/coding.md): the wavelet decomposition (M, J, wavelet), the bands that
// are coded and in which order, each band's quantisation step, and the number
// of bit-planes. With it, the symbol schedule of the stream is fixed: a step
// index names one (plane, pass, band, block) in this order
//   for plane p = planes - 1 .. 0:
//     for pass in {significance propagation, refinement, cleanup}:
//       for band b in bands (A_J, then D1 D2 D3 of level J, J - 1, ..., finest_level):
//         for block in the band's 8 x 8 blocks, row-major:
// so step k is plane planes - 1 - k / (3 B), pass (k / B) mod 3, and the
// (k mod B)-th block of the concatenated block lists (B = total_blocks()).
//
// Units. A band's coefficients are its spatial (periodic DWT) coefficients,
// c = c2r(X) / L^2 for the band's half array X (common/half_spectrum.h). Band b
// codes u = c / step_b, where step_b = delta / sqrt(gain_b) and gain_b is the
// energy of the band's synthesis basis function at full resolution (so one
// unit of u costs the same image error in every band); delta is the image-
// domain step (image units). image_range is the encoder's estimate of the
// image's max - min, the peak of the PSNR estimates it reports.

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "common/wavelet_bands.h"
#include "common/wavelet_filters.h"

namespace fwvr::coding {

inline constexpr int kBlockSide = 8;          // coefficients per block side
inline constexpr int kMaxPlanes = 30;         // magnitudes < 2^30
inline constexpr int kMaxCodedSize = 2048;    // largest M a decoder accepts (bounds its memory: ~10 bytes per pixel)
inline constexpr int kMaxSpatialLevels = 3;   // spatial DWT levels of A_J a layout may ask for

struct CodedBandInfo {
  int level = 0;                              // j (the approximation: J)
  BandKind kind = BandKind::kApproximation;
  int size = 0;                               // L_j = M / 2^j
  float step = 0.f;                           // coefficient units per quantisation unit, > 0
};

struct CodedLayout {
  Wavelet wavelet = Wavelet::kCdf97;
  int size = 0;           // M
  int levels = 0;         // J >= 1
  int finest_level = 1;   // finest detail level coded, 1..J+1 (J + 1: the approximation only)
  int planes = 0;         // bit-planes, 0..kMaxPlanes
  float delta = 0.f;      // image-domain step, image units
  float image_range = 0.f;  // estimated image max - min, image units
  // Later refinement bits raw (common/coding/bitplane_coder.h).
  bool lazy_refinement = false;
  // Zero-block cleanup (common/coding/bitplane_coder.h): an active block's
  // cleanup codes "nothing new here" as one symbol, and the coefficients
  // that follow a 1 (and a newly active block's) by 4 x 4 quadrants.
  bool zero_block = false;
  // Packed refinement (needs lazy_refinement): a block's first refinements
  // first, then its later (raw) refinement bits 8 at a time.
  bool packed_refinement = false;
  // One estimator per context instead of two mixed (common/coding/range_coder.h, SingleBit).
  bool one_estimator = false;
  // Haar and spline2 views only: the details travel less their prediction
  // from the level's approximation (common/coding/detail_prediction.h).
  bool detail_prediction = false;
  // K: A_J is coded as K more levels of a spatial DWT of its coefficients
  // (common/coding/spatial_dwt.h), bands of levels J + 1 .. J + K, 0..kMaxSpatialLevels.
  int spatial_levels = 0;
  std::vector<CodedBandInfo> bands;  // schedule order (above)

  int blocks_per_side(int band) const { return (bands[band].size + kBlockSide - 1) / kBlockSide; }
  uint64_t total_blocks() const;
  uint64_t total_steps() const { return static_cast<uint64_t>(planes) * 3 * total_blocks(); }
};

// The band order for (J, finest_level, K): A_{J+K}, then D1, D2, D3 of level
// J + K, ..., J + 1 (the spatial levels of A_J: all of them, whatever
// finest_level), then of level J, ..., finest_level; band j has size M / 2^j.
std::vector<CodedBandInfo> coded_band_order(int size, int levels, int finest_level, int spatial_levels = 0);

// Checks a layout from the network: M even in [8, kMaxCodedSize], J allowed by
// check_levels for the wavelet, finest_level in 1..J+1, the band list exactly
// coded_band_order(M, J, finest_level), every step finite and > 0, delta and
// image_range finite and >= 0, planes in 0..kMaxPlanes. Throws fwvr::Error
// ("coded view: ...").
void validate_layout(const CodedLayout& layout);

// Byte form (little-endian), for the wire and for the raw-buffer decoder:
//   "FWC2", u8 wavelet (0 haar, 1 spline2, 2 cdf97), u16 M, u8 J,
//   u8 finest_level, u8 planes, u8 options (bit 0: lazy refinement, bit 1:
//   zero-block cleanup, bit 2: packed refinement, only with bit 0, bit 3: one
//   estimator, bit 4: detail prediction, only for wavelets 0 and 1; the other bits 0), u8 spatial levels K, f32 delta, f32 image_range,
//   f32 step per band (in schedule order; the count follows from J, K and
//   finest_level): 20 + 4 x bands bytes. serialise_layout writes it;
//   parse_layout also reads the first coded servers' "FWC1" form, which is
//   the same without the options and K bytes (adaptive refinement, K = 0).
std::vector<uint8_t> serialise_layout(const CodedLayout& layout);
// Parses and validates; returns the layout and sets *consumed to the header's
// length. Throws fwvr::Error for a short, malformed or invalid header.
CodedLayout parse_layout(std::span<const uint8_t> bytes, size_t* consumed = nullptr);

}  // namespace fwvr::coding

namespace fwvr::coding {

// Energy of each band's synthesis basis function at full resolution, for the
// bands of `order` of a J = levels decomposition with `bank` (M = bank.size):
// a unit coefficient of band (j, kind) adds B[k] = 1 for every k to the
// accumulator through the nonpyramidal tables, so by Parseval its image has
//   gain = (1/M sum_k |F1[k]|^2) (1/M sum_k |F2[k]|^2),
// F = Phi_j = prod_{i<j} H_M[2^i k mod M] along a low-pass axis and
// Psi_j = G_M[2^(j-1) k mod M] Phi_{j-1} along a high-pass axis
// (client/fourier_wavelet_reconstruction.h). Products in double.
std::vector<double> band_gains(const FilterBank& bank, int levels, const std::vector<CodedBandInfo>& order);

}  // namespace fwvr::coding
