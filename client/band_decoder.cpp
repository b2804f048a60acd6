#include "client/band_decoder.h"

#include <string>

#include "client/fourier_wavelet_reconstruction.h"
#include "client/progressive_image.h"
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
    while (coder_.steps_done() < steps) {
      coder_.code_step();
      if (decoder_.overrun())  // (not require(): its message would be built every step)
        throw Error("coded view: step " + std::to_string(coder_.steps_done()) + " needs more than the " +
                    std::to_string(decoder_.bytes_held()) + " bytes held");
    }
  }
  failed_ = false;
}

void BandDecoder::current(int band, float* out) const {
  const coding::BandCodingState& s = coder_.bands()[band];
  const float step = layout_.bands[band].step;
  for (int r = 0; r < s.size; ++r)
    for (int c = 0; c < s.size; ++c) {
      const size_t i = static_cast<size_t>(r) * s.size + c;
      const uint8_t f = s.flags[s.flag_index(r, c)];
      float v = 0.f;
      if (f & coding::kSig) {
        v = (static_cast<float>(s.value[i]) + 0.5f * static_cast<float>(1u << s.known[i])) * step;
        if (f & coding::kNeg) v = -v;
      }
      out[i] = v;
    }
}

std::vector<float> BandDecoder::coefficients(int band) const {
  require(band >= 0 && band < static_cast<int>(layout_.bands.size()), "coded view: band index out of range");
  std::vector<float> out(sent_[band].size());
  current(band, out.data());
  return out;
}

int BandDecoder::refine(const std::function<void(int, BandKind, const HalfSpectrum&)>& sink) {
  int changed = 0;
  auto& states = coder_.bands();
  for (size_t b = 0; b < states.size(); ++b) {
    if (!states[b].dirty) continue;
    states[b].dirty = false;
    const int L = layout_.bands[b].size;
    AlignedVector<float> delta(static_cast<size_t>(L) * L);
    current(static_cast<int>(b), delta.data());
    std::vector<float>& last = sent_[b];
    for (size_t i = 0; i < delta.size(); ++i) {
      const float now = delta[i];
      delta[i] = now - last[i];
      last[i] = now;
    }
    auto it = r2c_.find(L);
    if (it == r2c_.end()) it = r2c_.emplace(L, FftPlan::r2c_3d(1, L, L, FftEffort::kEstimate)).first;
    HalfSpectrum change(L);
    it->second.execute_r2c(delta.data(), change.data());
    sink(layout_.bands[b].level, layout_.bands[b].kind, change);
    ++changed;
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
