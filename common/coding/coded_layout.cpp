#include "common/coding/coded_layout.h"

#include <cmath>
#include <complex>
#include <cstring>
#include <string>

#include "common/coding/detail_prediction.h"
#include "common/error.h"

namespace fwvr::coding {
namespace {

constexpr char kMagic1[4] = {'F', 'W', 'C', '1'};  // no options byte, no K
constexpr char kMagic2[4] = {'F', 'W', 'C', '2'};
constexpr unsigned kOptionLazy = 1;
constexpr unsigned kOptionZeroBlock = 2;
constexpr unsigned kOptionPacked = 4;
constexpr unsigned kOptionOneEstimator = 8;
constexpr unsigned kOptionDetailPrediction = 16;
constexpr unsigned kKnownOptions =
    kOptionLazy | kOptionZeroBlock | kOptionPacked | kOptionOneEstimator | kOptionDetailPrediction;

void put_u8(std::vector<uint8_t>& out, unsigned v) { out.push_back(static_cast<uint8_t>(v)); }
void put_u16(std::vector<uint8_t>& out, unsigned v) {
  out.push_back(static_cast<uint8_t>(v & 0xFF));
  out.push_back(static_cast<uint8_t>(v >> 8));
}
void put_f32(std::vector<uint8_t>& out, float f) {
  uint32_t v;
  std::memcpy(&v, &f, 4);
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<uint8_t>(v >> (8 * i)));
}

class Reader {
 public:
  explicit Reader(std::span<const uint8_t> b) : b_(b) {}
  void need(size_t n) const {
    require(b_.size() - pos_ >= n, "coded view: header truncated at byte " + std::to_string(pos_) + " of " +
                                       std::to_string(b_.size()));
  }
  unsigned u8() { need(1); return b_[pos_++]; }
  unsigned u16() { need(2); const unsigned v = b_[pos_] | (b_[pos_ + 1] << 8); pos_ += 2; return v; }
  float f32() {
    need(4);
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= static_cast<uint32_t>(b_[pos_ + i]) << (8 * i);
    pos_ += 4;
    float f;
    std::memcpy(&f, &v, 4);
    return f;
  }
  size_t pos() const { return pos_; }

 private:
  std::span<const uint8_t> b_;
  size_t pos_ = 0;
};

unsigned wavelet_code(Wavelet w) {
  switch (w) {
    case Wavelet::kHaar: return 0;
    case Wavelet::kSpline2: return 1;
    case Wavelet::kCdf97: return 2;
  }
  return 0;
}

}  // namespace

uint64_t CodedLayout::total_blocks() const {
  uint64_t n = 0;
  for (size_t b = 0; b < bands.size(); ++b) {
    const uint64_t s = static_cast<uint64_t>(blocks_per_side(static_cast<int>(b)));
    n += s * s;
  }
  return n;
}

std::vector<CodedBandInfo> coded_band_order(int size, int levels, int finest_level, int spatial_levels) {
  std::vector<CodedBandInfo> bands;
  const int top = levels + spatial_levels;
  bands.push_back({top, BandKind::kApproximation, size >> top, 0.f});
  for (int j = top; j >= finest_level; --j)
    for (int k = 1; k <= 3; ++k) bands.push_back({j, static_cast<BandKind>(k), size >> j, 0.f});
  return bands;
}

void validate_layout(const CodedLayout& l) {
  require(l.size >= 8 && l.size <= kMaxCodedSize && l.size % 2 == 0,
          "coded view: image size " + std::to_string(l.size) + " outside [8, " + std::to_string(kMaxCodedSize) +
              "] or odd");
  require(l.levels >= 1, "coded view: needs J >= 1, got " + std::to_string(l.levels));
  check_levels(l.wavelet, l.size, l.levels);
  require(l.finest_level >= 1 && l.finest_level <= l.levels + 1,
          "coded view: finest level " + std::to_string(l.finest_level) + " outside 1.." +
              std::to_string(l.levels + 1));
  require(l.planes >= 0 && l.planes <= kMaxPlanes,
          "coded view: " + std::to_string(l.planes) + " bit-planes, at most " + std::to_string(kMaxPlanes));
  require(std::isfinite(l.delta) && l.delta >= 0.f, "coded view: image step is not a finite number >= 0");
  require(std::isfinite(l.image_range) && l.image_range >= 0.f,
          "coded view: image range is not a finite number >= 0");
  require(!l.packed_refinement || l.lazy_refinement, "coded view: packed refinement without lazy refinement");
  require(!l.detail_prediction || has_detail_prediction(l.wavelet),
          "coded view: detail prediction on a " + wavelet_name(l.wavelet) + " view (only haar and spline2 have one)");
  require(l.spatial_levels >= 0 && l.spatial_levels <= kMaxSpatialLevels,
          "coded view: " + std::to_string(l.spatial_levels) + " spatial levels, at most " +
              std::to_string(kMaxSpatialLevels));
  if (l.spatial_levels > 0) {
    const int top = l.levels + l.spatial_levels;
    require(top < 30 && (l.size >> top) >= 2 && ((l.size >> top) << top) == l.size,
            "coded view: M = " + std::to_string(l.size) + " has no " + std::to_string(l.spatial_levels) +
                " spatial levels below J = " + std::to_string(l.levels));
  }
  const std::vector<CodedBandInfo> order = coded_band_order(l.size, l.levels, l.finest_level, l.spatial_levels);
  require(l.bands.size() == order.size(), "coded view: " + std::to_string(l.bands.size()) + " bands, expected " +
                                              std::to_string(order.size()));
  for (size_t b = 0; b < order.size(); ++b) {
    const CodedBandInfo& x = l.bands[b];
    require(x.level == order[b].level && x.kind == order[b].kind && x.size == order[b].size,
            "coded view: band " + std::to_string(b) + " is not in schedule order");
    require(std::isfinite(x.step) && x.step > 0.f,
            "coded view: band " + std::to_string(b) + " has a step that is not a finite number > 0");
  }
}

std::vector<uint8_t> serialise_layout(const CodedLayout& l) {
  std::vector<uint8_t> out(kMagic2, kMagic2 + 4);
  put_u8(out, wavelet_code(l.wavelet));
  put_u16(out, static_cast<unsigned>(l.size));
  put_u8(out, static_cast<unsigned>(l.levels));
  put_u8(out, static_cast<unsigned>(l.finest_level));
  put_u8(out, static_cast<unsigned>(l.planes));
  put_u8(out, (l.lazy_refinement ? kOptionLazy : 0u) | (l.zero_block ? kOptionZeroBlock : 0u) |
                 (l.packed_refinement ? kOptionPacked : 0u) | (l.one_estimator ? kOptionOneEstimator : 0u) |
                 (l.detail_prediction ? kOptionDetailPrediction : 0u));
  put_u8(out, static_cast<unsigned>(l.spatial_levels));
  put_f32(out, l.delta);
  put_f32(out, l.image_range);
  for (const CodedBandInfo& b : l.bands) put_f32(out, b.step);
  return out;
}

CodedLayout parse_layout(std::span<const uint8_t> bytes, size_t* consumed) {
  Reader in(bytes);
  in.need(4);
  const bool v2 = std::memcmp(bytes.data(), kMagic2, 4) == 0;
  require(v2 || std::memcmp(bytes.data(), kMagic1, 4) == 0, "coded view: header does not start with FWC2 or FWC1");
  for (int i = 0; i < 4; ++i) in.u8();
  CodedLayout l;
  const unsigned w = in.u8();
  require(w <= 2, "coded view: unknown wavelet code " + std::to_string(w));
  l.wavelet = w == 0 ? Wavelet::kHaar : w == 1 ? Wavelet::kSpline2 : Wavelet::kCdf97;
  l.size = static_cast<int>(in.u16());
  l.levels = static_cast<int>(in.u8());
  l.finest_level = static_cast<int>(in.u8());
  l.planes = static_cast<int>(in.u8());
  if (v2) {
    const unsigned options = in.u8();
    require((options & ~kKnownOptions) == 0, "coded view: unknown coder options " + std::to_string(options));
    l.lazy_refinement = (options & kOptionLazy) != 0;
    l.zero_block = (options & kOptionZeroBlock) != 0;
    l.packed_refinement = (options & kOptionPacked) != 0;
    l.one_estimator = (options & kOptionOneEstimator) != 0;
    l.detail_prediction = (options & kOptionDetailPrediction) != 0;
    l.spatial_levels = static_cast<int>(in.u8());
    require(l.spatial_levels <= kMaxSpatialLevels, "coded view: " + std::to_string(l.spatial_levels) +
                                                       " spatial levels, at most " + std::to_string(kMaxSpatialLevels));
  }
  l.delta = in.f32();
  l.image_range = in.f32();
  // Validate what fixes the band count before reading the steps.
  require(l.levels >= 1 && l.levels <= 16, "coded view: J = " + std::to_string(l.levels) + " outside 1..16");
  require(l.finest_level >= 1 && l.finest_level <= l.levels + 1,
          "coded view: finest level " + std::to_string(l.finest_level) + " outside 1.." +
              std::to_string(l.levels + 1));
  require(l.size >= 8 && l.size <= kMaxCodedSize, "coded view: image size " + std::to_string(l.size) +
                                                      " outside [8, " + std::to_string(kMaxCodedSize) + "]");
  if (l.spatial_levels > 0) {
    const int top = l.levels + l.spatial_levels;
    require((l.size >> top) >= 2 && ((l.size >> top) << top) == l.size,
            "coded view: M = " + std::to_string(l.size) + " has no " + std::to_string(l.spatial_levels) +
                " spatial levels below J = " + std::to_string(l.levels));
  }
  l.bands = coded_band_order(l.size, l.levels, l.finest_level, l.spatial_levels);
  for (CodedBandInfo& b : l.bands) b.step = in.f32();
  validate_layout(l);
  if (consumed) *consumed = in.pos();
  return l;
}

}  // namespace fwvr::coding

namespace fwvr::coding {

std::vector<double> band_gains(const FilterBank& bank, int levels, const std::vector<CodedBandInfo>& order) {
  const int M = bank.size;
  require(M >= 2 && bank.h.size() == static_cast<size_t>(M) && bank.g.size() == static_cast<size_t>(M),
          "band gains: filter bank tables are not of length M");
  // e_phi[j] = mean |Phi_j|^2, e_psi[j] = mean |Psi_j|^2.
  std::vector<std::complex<double>> phi(M, 1.0);
  std::vector<double> e_phi(levels + 1, 1.0), e_psi(levels + 1, 0.0);
  for (int j = 1; j <= levels; ++j) {
    const long long step = 1LL << (j - 1);
    double sp = 0, sq = 0;
    for (int k = 0; k < M; ++k) {
      const size_t idx = static_cast<size_t>((step * k) % M);
      const std::complex<double> psi = phi[k] * std::complex<double>(bank.g[idx]);
      phi[k] *= std::complex<double>(bank.h[idx]);
      sp += std::norm(phi[k]);
      sq += std::norm(psi);
    }
    e_phi[j] = sp / M;
    e_psi[j] = sq / M;
  }
  std::vector<double> gains;
  for (const CodedBandInfo& b : order) {
    require(b.level >= 1 && b.level <= levels, "band gains: band level outside 1..J");
    const int j = b.level;
    switch (b.kind) {
      case BandKind::kApproximation: gains.push_back(e_phi[j] * e_phi[j]); break;
      case BandKind::kDetail1:
      case BandKind::kDetail2: gains.push_back(e_phi[j] * e_psi[j]); break;
      case BandKind::kDetail3: gains.push_back(e_psi[j] * e_psi[j]); break;
    }
  }
  return gains;
}

}  // namespace fwvr::coding
