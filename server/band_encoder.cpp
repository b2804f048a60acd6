#include "server/band_encoder.h"

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <string>

#include "common/coding/bitplane_coder.h"
#include "common/coding/detail_prediction.h"
#include "common/coding/spatial_dwt.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/timing.h"
#include "server/quantiser.h"

namespace fwvr {
namespace {

using coding::BandCodingState;
using coding::BitplaneCoder;
using coding::CodedLayout;
using coding::EncoderSide;

// The c2r of a band, per band size for the thread (plans made once, under
// FFTW's planner lock inside FftPlan). FFTW's estimate plan of an L x L c2r
// is the columns' c2c in place, then the rows' c2r: it destroys its input,
// so it runs on a copy of the band. Where the same two passes planned apart
// are exactly that plan's (c2r_2d_is_split: L <= 128 here; at L = 256 FFTW
// picks other solvers for the 2-D plan), the columns go out of place from
// the band itself into the scratch and the rows from there: the same
// floats with no copy (0.225 M instructions of a 256^2 view).
struct C2rPlans {
  FftPlan whole;          // c2r_2d(L, L), on a copy
  FftPlan columns, rows;  // empty where c2r_2d_is_split is false
};

const C2rPlans& c2r_plans(int L) {
  thread_local std::map<int, C2rPlans> plans;
  auto it = plans.find(L);
  if (it == plans.end()) {
    const int h = L / 2 + 1;
    C2rPlans p;
    p.whole = FftPlan::c2r_2d(L, L, FftEffort::kEstimate);
    FftPlan columns = FftPlan::c2c_1d_many(L, h, h, 1, +1, FftEffort::kEstimate);
    FftPlan rows = FftPlan::c2r_1d_many(L, L, h, L, FftEffort::kEstimate);
    if (c2r_2d_is_split(p.whole, columns, rows)) {
      p.columns = std::move(columns);
      p.rows = std::move(rows);
    }
    it = plans.emplace(L, std::move(p)).first;
  }
  return it->second;
}

// c2r(X), row-major L x L, in the thread's buffer (valid until the next
// call; the scratch and the output buffer are reused across bands and views).
const float* spatial_unscaled(const HalfSpectrum& band) {
  const int L = band.size();
  thread_local AlignedVector<cfloat> scratch;
  thread_local AlignedVector<float> real;
  real.resize(static_cast<size_t>(L) * L);
  const C2rPlans& p = c2r_plans(L);
  // (read only: an out-of-place c2c keeps its input; the band's array is a
  // std::vector's, so its alignment is checked here)
  cfloat* const in = const_cast<cfloat*>(band.data());
  if (p.columns && fftw_simd_aligned(in)) {
    scratch.resize(band.count());
    p.columns.execute_c2c(in, scratch.data());
    p.rows.execute_c2r(scratch.data(), real.data());
  } else {
    scratch.assign(band.data(), band.data() + band.count());
    p.whole.execute_c2r(scratch.data(), real.data());
  }
  return real.data();
}

float unscaled_factor(int L) { return 1.f / (static_cast<float>(L) * static_cast<float>(L)); }

// c = c2r(X) / L^2, row-major L x L, into `out`.
void spatial_coefficients(const HalfSpectrum& band, std::vector<float>& out) {
  const float* real = spatial_unscaled(band);
  const float inv = unscaled_factor(band.size());
  out.resize(static_cast<size_t>(band.size()) * band.size());
  for (size_t i = 0; i < out.size(); ++i) out[i] = real[i] * inv;
}

const HalfSpectrum& band_of(const WaveletBands& bands, int level, BandKind kind) {
  if (kind == BandKind::kApproximation) return bands.approximation;
  return bands.details[level - 1][static_cast<int>(kind) - 1];
}

// The coder states of the thread's last view, reused by its next (the
// BitplaneCoder's reusing constructor: a 256^2 view's zero fill and
// allocations cost 0.54 M instructions). Holds about 20 bytes per
// coefficient of the largest view since, until the thread ends.
std::vector<BandCodingState>& spare_states() {
  thread_local std::vector<BandCodingState> states;
  return states;
}

// Smallest side of the top spatial band (JPEG 2000's five levels leave 8 x 8 at 256^2).
constexpr int kMinSpatialTop = 4;

// encode_view with the encoder's model fixed (the layout's one_estimator
// picks it): a ConfigurableBit's shifts in every update cost 4 % of the encode.
template <class Model>
EncodedView encode_with(const WaveletBands& bands, const FilterBank& bank, const CodingOptions& o,
                        const PacketSink& sink) {
  const auto t0 = std::chrono::steady_clock::now();
  const int M = bands.size, J = bands.levels;
  require(J >= 1, "band encoder: needs J >= 1");
  require(bank.size == M && bank.wavelet == bands.wavelet, "band encoder: filter bank does not match the bands");
  require(static_cast<int>(bands.details.size()) == J, "band encoder: bands hold the wrong number of levels");
  require(o.finest_level >= 1 && o.finest_level <= J + 1,
          "band encoder: finest level " + std::to_string(o.finest_level) + " outside 1.." + std::to_string(J + 1));
  require(std::isfinite(o.final_psnr_db) && o.final_psnr_db > 0 && o.final_psnr_db <= 200,
          "band encoder: final PSNR must be in (0, 200] dB");
  require(o.max_payload >= 16, "band encoder: max_payload must be >= 16 bytes");
  require(std::isfinite(o.target_psnr_db) && o.target_psnr_db >= 0, "band encoder: target PSNR must be >= 0");
  require(o.spatial_levels >= 0 && o.spatial_levels <= coding::kMaxSpatialLevels,
          "band encoder: spatial levels outside 0.." + std::to_string(coding::kMaxSpatialLevels));
  require(!sink || (o.byte_budget == 0 && o.target_psnr_db == 0 && o.code_bytes == 0 && o.start_byte == 0),
          "band encoder: a packet sink takes the whole stream (no budget, target, prefix or start byte)");

  EncodedView view;
  CodedLayout& layout = view.layout;
  layout.wavelet = bands.wavelet;
  layout.size = M;
  layout.levels = J;
  layout.finest_level = o.finest_level;
  // Spatial levels of A_J: as many as asked for while the top band keeps a side >= kMinSpatialTop.
  const int LJ = M >> J;
  int K = 0;
  while (K < o.spatial_levels && (LJ >> (K + 1)) >= kMinSpatialTop && ((LJ >> (K + 1)) << (K + 1)) == LJ) ++K;
  layout.spatial_levels = K;
  layout.bands = coding::coded_band_order(M, J, o.finest_level, K);
  // Layout band b <= ext is a spatial band of A_J; b > ext is the Fourier band all[b - ext].
  const size_t ext = 3 * static_cast<size_t>(K);
  // Every Fourier band, coded or not (the uncoded fine ones count in the error).
  const std::vector<coding::CodedBandInfo> all = coding::coded_band_order(M, J, 1);
  std::vector<double> gains = coding::band_gains(bank, J, all);
  layout.detail_prediction = o.predicts(bands.wavelet);
  if (layout.detail_prediction) {
    // The coded levels' units move the predicted details too (common/coding/detail_prediction.h).
    const std::vector<double> predicted = coding::predicted_gains(bands.wavelet, M, J, o.finest_level, all);
    for (size_t b = 0; b < all.size(); ++b)
      if (all[b].level >= o.finest_level) gains[b] = predicted[b];
  }

  for (size_t b = 0; b < all.size(); ++b) {
    const HalfSpectrum& x = band_of(bands, all[b].level, all[b].kind);
    require(x.size() == all[b].size, "band encoder: band of level " + std::to_string(all[b].level) +
                                         " has size " + std::to_string(x.size()));
  }

  // Image range from the approximation (see the header), the step from it.
  std::vector<float> approx;
  spatial_coefficients(bands.approximation, approx);
  bool finite = true;  // (require() in the loop would build its message per coefficient)
  for (float v : approx) finite &= std::isfinite(v);
  require(finite, "band encoder: a band has a non-finite coefficient");
  const auto [lo, hi] = std::minmax_element(approx.begin(), approx.end());
  double range = (static_cast<double>(*hi) - *lo) / std::ldexp(1.0, J);
  if (!(range > 0)) {
    double m = 0;
    for (const coding::CodedBandInfo& info : all) {
      const HalfSpectrum& x = band_of(bands, info.level, info.kind);
      const float* f = reinterpret_cast<const float*>(x.data());
      for (size_t i = 0; i < 2 * x.count(); ++i) m = std::max(m, static_cast<double>(std::fabs(f[i])));
    }
    range = m > 0 ? m : 1.0;
  }
  const double delta = range * std::pow(10.0, -o.final_psnr_db / 20.0) * std::sqrt(12.0);
  layout.delta = static_cast<float>(delta);
  layout.image_range = static_cast<float>(range);

  std::vector<double> steps(all.size());
  for (size_t b = 0; b < all.size(); ++b) steps[b] = delta / std::sqrt(gains[b]);
  // A spatial band's unit is a pattern of A_J coefficients whose energy is
  // spatial_band_energy, each of A_J's gain (their pictures taken as orthogonal).
  for (size_t b = 0; b < layout.bands.size(); ++b) {
    const coding::CodedBandInfo& info = layout.bands[b];
    const double gain = b <= ext && K > 0 ? gains[0] * coding::spatial_band_energy(LJ, K, info.level - J, info.kind)
                                          : gains[b - std::min(b, ext)];
    layout.bands[b].step = static_cast<float>(delta / std::sqrt(gain));
  }

  // The uncoded (finer) bands' error stays in the sum for ever; their energy
  // from the half array by Parseval, sum c^2 = (1/L^2) sum_full |X|^2 (columns
  // 0 and L/2 once, the others twice), without an inverse FFT.
  double error = 0;
  for (size_t b = layout.bands.size() - ext; b < all.size(); ++b) {
    const HalfSpectrum& x = band_of(bands, all[b].level, all[b].kind);
    const int L = x.size();
    double e = 0;
    for (int k2 = 0; k2 < L; ++k2)
      for (int k1 = 0; k1 <= L / 2; ++k1) e += (k1 == 0 || k1 == L / 2 ? 1.0 : 2.0) * std::norm(x(k1, k2));
    require(std::isfinite(e), "band encoder: a band has a non-finite coefficient");
    error += e / (static_cast<double>(L) * L) / (steps[b] * steps[b]);
  }

  // Quantise every coded band straight into the coder's state (one pass:
  // |u|, q, the sign, the error sum, each block's top plane).
  coding::RangeEncoder encoder;
  layout.lazy_refinement = o.lazy_refinement;
  layout.zero_block = o.zero_block;
  layout.packed_refinement = o.packed_refinement && o.lazy_refinement;
  layout.one_estimator = o.one_estimator;
  BitplaneCoder<EncoderSide, Model> coder(layout, std::move(spare_states()));
  coder.side.coder = &encoder;
  uint32_t max_mag = 0;
  const double max_u = std::ldexp(1.0, coding::kMaxPlanes);
  std::vector<float> own, approx_dwt;
  if (K > 0) {
    approx_dwt = approx;
    coding::spatial_dwt_forward(approx_dwt.data(), LJ, K);
  }
  // Detail prediction: the coded detail bands' spatial coefficients less
  // their prediction, level J first (A_J is the approximation above; each
  // level's synthesis gives the next finer one's before its details change).
  // predicted[j - 1][kind - 1], j >= finest_level.
  std::vector<std::array<std::vector<float>, 3>> predicted;
  if (layout.detail_prediction) {
    predicted.resize(J);
    std::vector<float> a = approx, finer;
    for (int j = J; j >= o.finest_level && j >= 1; --j) {
      std::array<std::vector<float>, 3>& d = predicted[j - 1];
      for (int k = 0; k < 3; ++k) spatial_coefficients(band_of(bands, j, static_cast<BandKind>(k + 1)), d[k]);
      const int L = M >> j;
      if (j > o.finest_level) {
        finer.resize(4 * static_cast<size_t>(L) * L);
        coding::wavelet_synthesis(bands.wavelet, a.data(), d[0].data(), d[1].data(), d[2].data(), L, finer.data());
      }
      coding::predict_forward(bands.wavelet, a.data(), d[0].data(), d[1].data(), d[2].data(), L);
      a.swap(finer);
    }
  }
  static_assert(coding::kBlockSide == 8, "the row kernels (server/quantiser.h) take blocks of 8 columns");
  constexpr size_t kBlockCoefs = coding::kBlockSide * coding::kBlockSide;
  const QuantiseRow quantise_row = quantise_row_kernel(best_row_kernel());
  for (size_t b = 0; b < layout.bands.size(); ++b) {
    BandCodingState& s = coder.bands()[b];
    // c[i] * c_scale is the coefficient: a Fourier band's c2r is scaled by
    // 1 / L^2 here, in the same float multiply as spatial_coefficients,
    // instead of in a pass of its own.
    const float* c = nullptr;
    float c_scale = 1.f;
    if (b > ext && layout.detail_prediction) {
      c = predicted[all[b - ext].level - 1][static_cast<int>(all[b - ext].kind) - 1].data();
    } else if (b > ext) {
      const HalfSpectrum& x = band_of(bands, all[b - ext].level, all[b - ext].kind);
      c = spatial_unscaled(x);
      c_scale = unscaled_factor(x.size());
    } else if (K > 0) {
      const coding::SpatialBandRect rect =
          coding::spatial_band_rect(LJ, layout.bands[b].level - J, layout.bands[b].kind);
      own.resize(static_cast<size_t>(rect.size) * rect.size);
      for (int r = 0; r < rect.size; ++r)
        std::copy_n(&approx_dwt[static_cast<size_t>(rect.row + r) * LJ + rect.col], rect.size,
                    &own[static_cast<size_t>(r) * rect.size]);
    }
    if (b <= ext) c = b == 0 && K == 0 ? approx.data() : own.data();
    const double inv = 1.0 / static_cast<double>(layout.bands[b].step);
    const int L = s.size;
    const size_t nblocks = static_cast<size_t>(s.blocks) * s.blocks;
    s.mag.resize(nblocks * 64);  // block-major (BandCodingState::coef_index)
    s.absu.resize(nblocks * 64);
    s.top.resize(nblocks * 64);
    s.block_top.assign(nblocks, 0);
    bool ok = true;
    for (int r = 0; r < L; ++r) {
      // Row r's first block; the next blocks of the row a block's 64 coefficients on (BandCodingState::coef_index).
      const size_t at = s.coef_index(r, 0);
      const uint32_t any = quantise_row(&c[static_cast<size_t>(r) * L], L, c_scale, inv, max_u, kBlockCoefs, &s.absu[at],
                                        &s.mag[at], &s.top[at], &s.flags[s.flag_index(r, 0)],
                                        &s.block_top[static_cast<size_t>(r / coding::kBlockSide) * s.blocks], error, ok);
      max_mag |= any;  // only its bit width is used (that of the largest q)
    }
    if (!ok) {
      for (size_t i = 0; i < static_cast<size_t>(L) * L; ++i)
        require(std::isfinite(c[i]), "band encoder: a band has a non-finite coefficient");
      throw Error("band encoder: final PSNR too high for 30 bit-planes");
    }
  }
  layout.planes = max_mag ? std::bit_width(max_mag) : 0;
  coding::validate_layout(layout);
  coder.restart();  // the schedule's length follows from the planes
  coder.set_error_sum(error);

  view.psnr_scale = {range, delta * delta / (static_cast<double>(M) * M)};
  const double target_error =
      o.target_psnr_db > 0 ? range * range * std::pow(10.0, -o.target_psnr_db / 10.0) / view.psnr_scale.mse_per_unit
                           : -1.0;

  // Code until the selected prefix's bytes are final (or the stream ends).
  require(o.code_bytes == 0 || (o.byte_budget == 0 && o.target_psnr_db == 0 && o.start_byte == 0),
          "band encoder: prefix coding (code_bytes) takes no budget, target or start byte");
  uint64_t stop_bytes = o.byte_budget ? o.start_byte + o.byte_budget
                        : o.code_bytes ? o.code_bytes
                                       : std::numeric_limits<uint64_t>::max();
  view.marks.reserve(1024);
  view.marks.push_back({4, 0, coder.error_sum()});
  if (target_error >= 0 && coder.error_sum() <= target_error) stop_bytes = std::min<uint64_t>(stop_bytes, 4);
  // Prefix coding goes on until a usable mark (one at or below the final
  // bytes) reaches code_bytes: a single long step may end past it while its
  // mark is not final yet.
  size_t usable = 0;
  auto more = [&](uint64_t final_bytes) {
    if (!o.code_bytes) return final_bytes < stop_bytes;
    while (usable + 1 < view.marks.size() && view.marks[usable + 1].bytes <= final_bytes) ++usable;
    return view.marks[usable].bytes < o.code_bytes;
  };
  // The packet that starts at `pos` and may end at `limit`: up to the last
  // mark <= limit (inside the step when one step alone is longer), labelled
  // with the last mark <= its end.
  const auto cut = [&](uint64_t pos, uint64_t limit) {
    const auto last_mark_at_or_below = [&](uint64_t v) {
      return *std::prev(std::upper_bound(view.marks.begin(), view.marks.end(), v,
                                         [](uint64_t x, const RateMark& m) { return x < m.bytes; }));
    };
    const RateMark& m = last_mark_at_or_below(limit);
    const uint64_t stop = m.bytes > pos ? m.bytes : limit;  // one step longer than a packet: cut inside it
    const RateMark& at = last_mark_at_or_below(stop);
    return CodedPacket{pos, static_cast<uint32_t>(stop - pos), at.steps, static_cast<float>(view.psnr_db(at))};
  };
  // Streamed (sink): the packet at `next` is the whole stream's as soon as
  // its bytes are final and the marks up to its limit next + max_payload
  // can no longer change (a later mark exists: the one at `at`, the
  // decoder's position after the step just coded, is always beyond the final
  // bytes). The end of the stream is farther still, so the whole-stream loop
  // below would cut it with the same limit: the same packet.
  uint64_t next = 0;
  bool stopped = false;
  const auto stream_packets = [&](uint64_t at, uint64_t final_bytes) {
    const size_t before = view.packets.size();
    while (next + o.max_payload <= final_bytes && next + o.max_payload < at) {
      view.packets.push_back(cut(next, next + o.max_payload));
      next += view.packets.back().length;
    }
    if (view.packets.size() == before) return true;
    stopped = !sink(layout, std::span<const uint8_t>(encoder.out()), std::span<const CodedPacket>(view.packets));
    return !stopped;
  };
  // Step by step: a mark after each, and more() before the next.
  if (!coder.finished() && more(encoder.final_bytes())) {
    // Once per step that codes something (12,600 for a 256^2 view): the
    // options are copied in, so that the marks' stores (which could alias
    // them through the references) do not reload them.
    const bool has_target = target_error >= 0, has_sink = static_cast<bool>(sink), prefix = o.code_bytes != 0;
    const uint64_t max_payload = o.max_payload;
    coder.run(std::numeric_limits<uint64_t>::max(),
              [&, has_target, has_sink, prefix, max_payload, target_error](uint64_t at, uint64_t final_bytes, double err)
                  __attribute__((always_inline)) {
      // (run() skips the steps that code nothing: the last mark holds until the step before this one.)
      const uint64_t done = coder.steps_done();
      RateMark& last = view.marks.back();
      if (at != last.bytes) {
        last.steps = done - 1;
        view.marks.push_back({at, done, err});
      } else {
        last.steps = done, last.error = err;
      }
      if (has_target && err <= target_error) stop_bytes = std::min(stop_bytes, at);
      if (has_sink && final_bytes >= next + max_payload && !stream_packets(at, final_bytes)) return false;
      return prefix ? more(final_bytes) : final_bytes < stop_bytes;
    });
  }
  view.complete = coder.finished();
  spare_states() = coder.take_states();  // (an exception before here leaves none: the next view allocates)
  if (view.complete) encoder.flush();
  view.stream = encoder.out();
  if (view.complete) {
    assert(view.stream.size() == view.marks.back().bytes);
  } else {
    // Marks beyond the final bytes are not usable yet.
    while (view.marks.size() > 1 && view.marks.back().bytes > view.stream.size()) view.marks.pop_back();
  }

  // Packets over [start_byte, end).
  const uint64_t total = view.stream.size();
  require(o.start_byte <= total || !view.complete, "band encoder: start byte beyond the end of the stream");
  uint64_t end = view.complete ? total : view.marks.back().bytes;
  if (o.byte_budget || target_error >= 0) {
    const uint64_t cut_at = std::min(end, stop_bytes);
    // Largest mark at or below the cut.
    auto it = std::upper_bound(view.marks.begin(), view.marks.end(), cut_at,
                               [](uint64_t v, const RateMark& m) { return v < m.bytes; });
    end = it == view.marks.begin() ? 0 : std::prev(it)->bytes;
  }
  // (A stopped stream keeps the packets it streamed: nothing after them is final.)
  uint64_t pos = sink ? next : o.start_byte;
  while (pos < end && !(stopped && !view.complete)) {
    // A prefix stops before the first packet whose limit the prefix's end
    // would cut (the whole stream's packet there may be longer).
    if (o.code_bytes && !view.complete && pos + o.max_payload > end) break;
    view.packets.push_back(cut(pos, std::min<uint64_t>(pos + o.max_payload, end)));
    pos += view.packets.back().length;
  }
  view.encode_ms = ms_since(t0);
  return view;
}

}  // namespace

double PsnrScale::operator()(double error) const {
  const double mse = mse_per_unit * std::max(error, 0.0);
  if (mse <= 0) return 999.0;
  if (range <= 0) return -999.0;
  return std::min(999.0, 10.0 * std::log10(range * range / mse));
}

EncodedView encode_view(const WaveletBands& bands, const FilterBank& bank, const CodingOptions& o,
                        const PacketSink& sink) {
  return o.one_estimator ? encode_with<coding::SingleBit>(bands, bank, o, sink)
                         : encode_with<coding::AdaptiveBit>(bands, bank, o, sink);
}

}  // namespace fwvr
