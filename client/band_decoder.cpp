#include "client/band_decoder.h"

#include <algorithm>
#include <array>
#include <string>

#include "client/fourier_wavelet_reconstruction.h"
#include "client/progressive_image.h"
#include "common/coding/detail_prediction.h"
#include "common/coding/spatial_dwt.h"
#include "common/error.h"

namespace fwvr {
namespace {

const coding::CodedLayout& validated(const coding::CodedLayout& layout) {
  coding::validate_layout(layout);
  return layout;
}

}  // namespace

BandDecoder::BandDecoder(const coding::CodedLayout& layout) : layout_(validated(layout)), coder_(layout_) {
  coder_.side.coder = &decoder_;
  sent_.resize(layout_.bands.size());
  for (size_t b = 0; b < layout_.bands.size(); ++b)
    sent_[b].assign(static_cast<size_t>(layout_.bands[b].size) * layout_.bands[b].size, 0.f);
  if (layout_.spatial_levels > 0) {
    const int LJ = layout_.size >> layout_.levels;
    sent_[0].assign(static_cast<size_t>(LJ) * LJ, 0.f);  // A_J as last handed on (the spatial bands' inverse)
    for (int b = 1; b <= 3 * layout_.spatial_levels; ++b) sent_[b].clear();
  }
  max_bytes_ = 16ull * layout_.size * layout_.size + 1024;
}

void BandDecoder::feed(uint64_t offset, std::span<const uint8_t> bytes, uint64_t steps) {
  require(!failed_, "coded view: the decoder has already failed");
  failed_ = true;  // until this call completes
  const uint64_t held = decoder_.bytes_held();
  require(offset <= held, "coded view: bytes from offset " + std::to_string(offset) + " but only " +
                              std::to_string(held) + " held (a gap)");
  const uint64_t skip = std::min<uint64_t>(held - offset, bytes.size());
  require(held + (bytes.size() - skip) <= max_bytes_,
          "coded view: more bytes than any stream of this layout can have (" + std::to_string(max_bytes_) + ")");
  decoder_.append(bytes.subspan(skip));
  require(steps <= coder_.total_steps(), "coded view: " + std::to_string(steps) + " steps, the schedule has " +
                                             std::to_string(coder_.total_steps()));
  if (steps > coder_.steps_done()) {
    require(decoder_.start(), "coded view: steps claimed decodable before the first 4 bytes");
    // Stops after the first step that read past the bytes held.
    const uint64_t held_now = decoder_.bytes_held();
    coder_.run(steps - coder_.steps_done(),
               [held_now](uint64_t position, uint64_t, double) { return position <= held_now; });
    if (decoder_.overrun())  // (not require(): its message would be built every step)
      throw Error("coded view: step " + std::to_string(coder_.steps_done()) + " needs more than the " +
                  std::to_string(decoder_.bytes_held()) + " bytes held");
  }
  failed_ = false;
}

void BandDecoder::current(int band, float* out) const {
  const coding::BandCodingState& s = coder_.bands()[band];
  const float step = layout_.bands[band].step;
  for (int r = 0; r < s.size; ++r)
    for (int c = 0; c < s.size; ++c) {
      const size_t i = s.coef_index(r, c);
      const uint16_t f = s.flags[s.flag_index(r, c)];
      float v = 0.f;
      if (f & coding::kSig) {
        v = (static_cast<float>(s.value[i]) + 0.5f * static_cast<float>(1u << s.known[i])) * step;
        if (f & coding::kNeg) v = -v;
      }
      out[static_cast<size_t>(r) * s.size + c] = v;
    }
}

std::vector<float> BandDecoder::coefficients(int band) const {
  require(band >= 0 && band < static_cast<int>(layout_.bands.size()), "coded view: band index out of range");
  std::vector<float> out(static_cast<size_t>(layout_.bands[band].size) * layout_.bands[band].size);
  current(band, out.data());
  return out;
}

const FftPlan& BandDecoder::r2c_plan(int L) {
  auto it = r2c_.find(L);
  if (it == r2c_.end()) it = r2c_.emplace(L, FftPlan::r2c_3d(1, L, L, FftEffort::kEstimate)).first;
  return it->second;
}

void BandDecoder::current_approximation(float* out) const {
  const int K = layout_.spatial_levels;
  if (K == 0) return current(0, out);
  // The Mallat layout filled from the current estimates, then the inverse DWT.
  const int J = layout_.levels, LJ = layout_.size >> J;
  std::vector<float> band;
  for (int b = 0; b <= 3 * K; ++b) {
    const coding::SpatialBandRect rect = coding::spatial_band_rect(LJ, layout_.bands[b].level - J, layout_.bands[b].kind);
    band.resize(static_cast<size_t>(rect.size) * rect.size);
    current(b, band.data());
    for (int r = 0; r < rect.size; ++r)
      std::copy_n(&band[static_cast<size_t>(r) * rect.size], rect.size, &out[static_cast<size_t>(rect.row + r) * LJ + rect.col]);
  }
  coding::spatial_dwt_inverse(out, LJ, K);
}

template <class SendChange>
int BandDecoder::refine_predicted(SendChange& send_change) {
  // The details are the decoded ones less the prediction from the current
  // approximation of their level (common/coding/detail_prediction.h),
  // so a change of a coarser band changes every finer one: from the
  // coarsest changed level on, every level's bands are handed on again.
  auto& states = coder_.bands();
  const int J = layout_.levels, M = layout_.size;
  const size_t first = 1 + 3 * static_cast<size_t>(layout_.spatial_levels);  // A_J's coded bands
  int top = 0;  // coarsest level with a change (0: none)
  for (size_t b = 0; b < states.size(); ++b) {
    if (!states[b].dirty) continue;
    states[b].dirty = false;
    top = std::max(top, b < first ? J + 1 : layout_.bands[b].level);
  }
  if (top == 0) return 0;
  int changed = 0;
  const int LJ = M >> J;
  AlignedVector<float> a(static_cast<size_t>(LJ) * LJ), finer;
  current_approximation(a.data());
  AlignedVector<float> approx;  // A_J's values, handed on after the details (a is the finer levels' below)
  if (top > J) approx.assign(a.begin(), a.end());
  std::array<AlignedVector<float>, 3> d;
  for (int j = J; j >= layout_.finest_level; --j) {
    const int L = M >> j;
    // Layout band of (j, D1): after A_J's bands, three per level from J down.
    const size_t b1 = first + 3 * static_cast<size_t>(J - j);
    for (int k = 0; k < 3; ++k) {
      d[k].resize(static_cast<size_t>(L) * L);
      current(static_cast<int>(b1 + k), d[k].data());
    }
    coding::predict_inverse(layout_.wavelet, a.data(), d[0].data(), d[1].data(), d[2].data(), L);
    if (j > layout_.finest_level) {
      finer.resize(4 * static_cast<size_t>(L) * L);
      coding::wavelet_synthesis(layout_.wavelet, a.data(), d[0].data(), d[1].data(), d[2].data(), L, finer.data());
    }
    if (j <= top)
      for (int k = 0; k < 3; ++k) changed += send_change(d[k], sent_[b1 + k], L, j, static_cast<BandKind>(k + 1), true);
    a.swap(finer);
  }
  if (top > J) changed += send_change(approx, sent_[0], LJ, J, BandKind::kApproximation, true);
  return changed;
}

int BandDecoder::refine(const std::function<void(int, BandKind, const HalfSpectrum&)>& sink) {
  int changed = 0;
  // The change of an L x L band's spatial values since the last refine
  // (`last` becomes `values`), to the Fourier domain, into the sink.
  // Returns 1, or 0 and hands nothing on where skip_same and no value changed.
  auto send_change = [&](AlignedVector<float>& values, std::vector<float>& last, int L, int level, BandKind kind,
                         bool skip_same = false) -> int {
    bool any = !skip_same;
    for (size_t i = 0; i < values.size(); ++i) {
      const float now = values[i];
      values[i] = now - last[i];
      any |= values[i] != 0.f;
      last[i] = now;
    }
    if (!any) return 0;
    HalfSpectrum change(L);
    r2c_plan(L).execute_r2c(values.data(), change.data());
    sink(level, kind, change);
    return 1;
  };
  auto& states = coder_.bands();
  size_t first = 0;
  const int K = layout_.spatial_levels;
  if (layout_.detail_prediction) return refine_predicted(send_change);
  if (K > 0) {
    // A_J from its spatial bands (common/coding/spatial_dwt.h), then the
    // change since the last refine as for any band.
    first = 1 + 3 * static_cast<size_t>(K);
    bool dirty = false;
    for (size_t b = 0; b < first; ++b) dirty |= states[b].dirty, states[b].dirty = false;
    if (dirty) {
      const int J = layout_.levels, LJ = layout_.size >> J;
      AlignedVector<float> a(static_cast<size_t>(LJ) * LJ);
      current_approximation(a.data());
      changed += send_change(a, sent_[0], LJ, J, BandKind::kApproximation);
    }
  }
  for (size_t b = first; b < states.size(); ++b) {
    if (!states[b].dirty) continue;
    states[b].dirty = false;
    const int L = layout_.bands[b].size;
    AlignedVector<float> delta(static_cast<size_t>(L) * L);
    current(static_cast<int>(b), delta.data());
    changed += send_change(delta, sent_[b], L, layout_.bands[b].level, layout_.bands[b].kind);
  }
  return changed;
}

int BandDecoder::refine(ProgressiveImage& image) {
  require(image.size() == layout_.size && image.levels() == layout_.levels,
          "coded view: progressive image of M = " + std::to_string(image.size()) + ", J = " +
              std::to_string(image.levels()) + " for a view of M = " + std::to_string(layout_.size) +
              ", J = " + std::to_string(layout_.levels));
  return refine([&](int level, BandKind kind, const HalfSpectrum& change) { image.add_change(level, kind, change); });
}

void decode_coded_buffer(std::span<const uint8_t> data) {
  size_t used = 0;
  const coding::CodedLayout layout = coding::parse_layout(data, &used);
  require(data.size() - used >= 8, "coded view: buffer has no step count");
  uint64_t steps = 0;
  for (int i = 0; i < 8; ++i) steps |= static_cast<uint64_t>(data[used + i]) << (8 * i);
  used += 8;
  BandDecoder decoder(layout);
  decoder.feed(0, data.subspan(used), steps);
  const FilterBank& bank = *shared_filter_bank(layout.wavelet, layout.size);
  NonpyramidalReconstructor reconstructor(bank, layout.levels);
  HalfSpectrum acc(layout.size);
  decoder.refine([&](int level, BandKind kind, const HalfSpectrum& change) {
    reconstructor.add(acc, level, kind, change);
  });
}

}  // namespace fwvr
