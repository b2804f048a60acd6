#include "common/coding/detail_prediction.h"

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "common/error.h"

namespace fwvr::coding {
namespace {

// The predictor P(s)_n = sum_i p_i s_n+i (header), i = first .. first + size - 1.
struct Predictor {
  int first = 0;
  std::vector<double> p;
};

Predictor predictor_of(Wavelet wavelet) {
  if (wavelet == Wavelet::kHaar) return {-1, {-1.0 / 8, 0.0, 1.0 / 8}};
  const double a = 15.0 / 256, b = -7.0 / 768;  // spline2
  return {-2, {b, a, -a - b, -a - b, a, b}};
}

// The predictor's taps in float, zero taps left out (Haar's middle one), in
// increasing i: the sum of each output is formed in that order.
struct FloatTaps {
  std::vector<int> offset;
  std::vector<float> value;
};

FloatTaps float_taps_of(const Predictor& pr) {
  FloatTaps t;
  for (size_t i = 0; i < pr.p.size(); ++i)
    if (pr.p[i] != 0) {
      t.offset.push_back(pr.first + static_cast<int>(i));
      t.value.push_back(static_cast<float>(pr.p[i]));
    }
  return t;
}

int wrap(int n, int L) { return ((n % L) + L) % L; }

// y = k x (assign) or y += k x over n values: one tap of a filter applied
// to a whole row, so that a sum over taps, formed tap by tap in increasing
// order, vectorises over the row.
void scaled_add(float k, const float* x, size_t n, bool assign, float* y) {
  if (assign)
    for (size_t c = 0; c < n; ++c) y[c] = k * x[c];
  else
    for (size_t c = 0; c < n; ++c) y[c] += k * x[c];
}

// x[-pad .. n + pad) of the periodic row x[0 .. n), into ext (size n + 2 pad).
void periodic_copy(const float* x, int n, int pad, float* ext) {
  for (int i = -pad; i < n + pad; ++i) ext[i + pad] = x[wrap(i, n)];
}

// out[r][c] += sign * P_c(in)[r][c], c + i mod L, from a padded copy of
// each row. For Haar this is sign (in[r][c + 1] - in[r][c - 1]) / 8 to the
// bit: the power-of-two taps scale exactly, so (-x_c-1 / 8) + x_c+1 / 8
// rounds as (x_c+1 - x_c-1) / 8.
void add_predict_c(const FloatTaps& t, const float* in, float* out, int L, float sign) {
  if (L == 1) return;  // every s_n+i is s_0 and the taps sum to 0: no prediction
  const size_t n = t.value.size();
  const int pad = std::max(-t.offset.front(), t.offset.back());
  std::vector<float> ext(static_cast<size_t>(L) + 2 * pad), sum(static_cast<size_t>(L));
  for (int r = 0; r < L; ++r) {
    periodic_copy(in + static_cast<size_t>(r) * L, L, pad, ext.data());
    // sum_c = sum_i k_i x_c+i in increasing i.
    for (size_t i = 0; i < n; ++i)
      scaled_add(sign * t.value[i], ext.data() + pad + t.offset[i], sum.size(), i == 0, sum.data());
    float* y = out + static_cast<size_t>(r) * L;
    for (int c = 0; c < L; ++c) y[c] += sum[c];
  }
}

// out[r][c] += sign * P_r(in)[r][c], r + i mod L.
void add_predict_r(const FloatTaps& t, const float* in, float* out, int L, float sign) {
  if (L == 1) return;  // (as above)
  const size_t n = t.value.size();
  std::vector<float> sum(static_cast<size_t>(L));
  for (int r = 0; r < L; ++r) {
    for (size_t i = 0; i < n; ++i)  // (as in add_predict_c)
      scaled_add(sign * t.value[i], in + static_cast<size_t>(wrap(r + t.offset[i], L)) * L, sum.size(), i == 0,
                 sum.data());
    float* y = out + static_cast<size_t>(r) * L;
    for (int c = 0; c < L; ++c) y[c] += sum[c];
  }
}

// Haar's synthesis in closed form: A_j[2r + a][2c + b] = (A + s_b D1 + s_a D2
// + s_a s_b D3)[r][c] / 2, s_0 = +1, s_1 = -1 (the product of the two 1-D
// steps x_2n = (s + d)/sqrt2, x_2n+1 = (s - d)/sqrt2, with the exact 1/2).
void haar_synthesis(const float* a, const float* d1, const float* d2, const float* d3, int L, float* finer) {
  const size_t W = 2 * static_cast<size_t>(L);
  for (int r = 0; r < L; ++r)
    for (int c = 0; c < L; ++c) {
      const size_t i = static_cast<size_t>(r) * L + c;
      const float A = a[i], X = d1[i], Y = d2[i], Z = d3[i];
      float* top = finer + 2 * r * W + 2 * c;
      top[0] = 0.5f * (A + X + Y + Z);
      top[1] = 0.5f * (A - X + Y - Z);
      top[W] = 0.5f * (A + X - Y - Z);
      top[W + 1] = 0.5f * (A - X - Y + Z);
    }
}

// The synthesis x_n = sum_k h_n-2k s_k + g_n-2k d_k in polyphase form:
// output x_2m+p takes tap t of a filter (t = p mod 2) at k = m - (t - p)/2,
// so x_2m+p = sum over (o, c) in phase p of c v_m+o, o = (p - t)/2.
struct Phase {
  std::vector<int> s_offset, d_offset;
  std::vector<float> s_tap, d_tap;
};
struct Polyphase {
  Phase phase[2];
  int pad = 0;  // largest |o|
};

Polyphase polyphase_of(const FilterTaps& f) {
  Polyphase out;
  auto add = [&](const Filter1D& filter, bool high) {
    for (size_t i = 0; i < filter.taps.size(); ++i) {
      const int t = filter.first + static_cast<int>(i), p = ((t % 2) + 2) % 2, o = (p - t) / 2;
      Phase& ph = out.phase[p];
      (high ? ph.d_offset : ph.s_offset).push_back(o);
      (high ? ph.d_tap : ph.s_tap).push_back(static_cast<float>(filter.taps[i]));
      out.pad = std::max(out.pad, std::abs(o));
    }
  };
  add(f.h, false);
  add(f.g, true);
  return out;
}

// Everything a wavelet's prediction uses, built once per wavelet: the
// predictor, its float taps, the synthesis filters h, g
// (common/wavelet_filters.h) and their polyphase form.
struct Tables {
  Predictor predictor;
  FloatTaps taps;
  FilterTaps synthesis;
  Polyphase polyphase;
};

const Tables& tables(Wavelet wavelet) {
  auto make = [](Wavelet w) {
    Tables t{predictor_of(w), {}, filter_taps(w), {}};
    t.taps = float_taps_of(t.predictor);
    t.polyphase = polyphase_of(t.synthesis);
    return t;
  };
  static const Tables haar = make(Wavelet::kHaar), spline2 = make(Wavelet::kSpline2);
  require(has_detail_prediction(wavelet), "detail prediction: no predictor for wavelet " + wavelet_name(wavelet));
  return wavelet == Wavelet::kHaar ? haar : spline2;
}

// v_m = sum_i c_i x_m+o_i (i = 0 assigns), m in [0, L), for a polyphase's taps on a padded row.
void add_taps(const std::vector<int>& offset, const std::vector<float>& tap, const float* x, int L, bool first,
              float* v) {
  for (size_t i = 0; i < tap.size(); ++i) scaled_add(tap[i], x + offset[i], static_cast<size_t>(L), first && i == 0, v);
}

// One row: x (2L) from s and d (L each), through padded copies sx, dx and
// the phases' sums ph0, ph1 (L each).
void synthesise_row(const Polyphase& pp, const float* s, const float* d, int L, float* sx, float* dx, float* ph0,
                    float* ph1, float* x) {
  periodic_copy(s, L, pp.pad, sx);
  periodic_copy(d, L, pp.pad, dx);
  float* const sums[2] = {ph0, ph1};
  for (int p = 0; p < 2; ++p) {
    const Phase& ph = pp.phase[p];
    add_taps(ph.s_offset, ph.s_tap, sx + pp.pad, L, true, sums[p]);
    add_taps(ph.d_offset, ph.d_tap, dx + pp.pad, L, ph.s_tap.empty(), sums[p]);
  }
  for (int m = 0; m < L; ++m) {
    x[2 * m] = ph0[m];
    x[2 * m + 1] = ph1[m];
  }
}

// 1-D synthesis energy of a unit at level `level` (high: in d, else in s) of
// an M-long predicted transform: d = d' - P(s) at every level from `level`
// down to `finest` on the way, then the synthesis x_n = sum_k h_n-2k s_k + g_n-2k d_k.
double energy_1d(Wavelet wavelet, int M, int level, int finest, bool high) {
  const FilterTaps& taps = tables(wavelet).synthesis;
  const Predictor& pr = tables(wavelet).predictor;
  const int n = M >> level;
  std::vector<double> s(static_cast<size_t>(n), 0.0), d(static_cast<size_t>(n), 0.0);
  (high ? d : s)[0] = 1.0;
  for (int l = level; l >= 1; --l) {
    const int len = M >> l;
    if (len > 1 && l >= finest)
      for (int i = 0; i < len; ++i)
        for (size_t t = 0; t < pr.p.size(); ++t) d[i] -= pr.p[t] * s[wrap(i + pr.first + static_cast<int>(t), len)];
    std::vector<double> x(2 * static_cast<size_t>(len), 0.0);
    for (int k = 0; k < len; ++k) {
      for (size_t t = 0; t < taps.h.taps.size(); ++t)
        x[wrap(2 * k + taps.h.first + static_cast<int>(t), 2 * len)] += taps.h.taps[t] * s[k];
      for (size_t t = 0; t < taps.g.taps.size(); ++t)
        x[wrap(2 * k + taps.g.first + static_cast<int>(t), 2 * len)] += taps.g.taps[t] * d[k];
    }
    s = std::move(x);
    d.assign(s.size(), 0.0);
  }
  double e = 0;
  for (double v : s) e += v * v;
  return e;
}

}  // namespace

bool has_detail_prediction(Wavelet wavelet) { return wavelet == Wavelet::kHaar || wavelet == Wavelet::kSpline2; }

void predict_forward(Wavelet wavelet, const float* a, float* d1, float* d2, float* d3, int L) {
  const FloatTaps& t = tables(wavelet).taps;
  // D3 first: it takes the unpredicted D2 and the predicted D1.
  add_predict_c(t, d2, d3, L, 1.f);
  add_predict_c(t, a, d1, L, 1.f);
  add_predict_r(t, a, d2, L, 1.f);
  add_predict_r(t, d1, d3, L, 1.f);
}

void predict_inverse(Wavelet wavelet, const float* a, float* d1, float* d2, float* d3, int L) {
  const FloatTaps& t = tables(wavelet).taps;
  add_predict_r(t, d1, d3, L, -1.f);  // with D1' (before D1 is restored)
  add_predict_c(t, a, d1, L, -1.f);
  add_predict_r(t, a, d2, L, -1.f);
  add_predict_c(t, d2, d3, L, -1.f);  // with D2 (restored)
}

void wavelet_synthesis(Wavelet wavelet, const float* a, const float* d1, const float* d2, const float* d3, int L,
                       float* finer) {
  if (wavelet == Wavelet::kHaar) return haar_synthesis(a, d1, d2, d3, L, finer);
  const Polyphase& pp = tables(wavelet).polyphase;
  const size_t W = 2 * static_cast<size_t>(L);
  // Along c: low[r] from (A, D1) and high[r] from (D2, D3), rows of W; then
  // along r, each output row from the rows of low and high its phase takes.
  std::vector<float> low(static_cast<size_t>(L) * W), high(low.size());
  std::vector<float> sx(static_cast<size_t>(L) + 2 * pp.pad), dx(sx.size()), ph0(static_cast<size_t>(L)),
      ph1(ph0.size());
  for (int r = 0; r < L; ++r) {
    const size_t in = static_cast<size_t>(r) * L, out = static_cast<size_t>(r) * W;
    synthesise_row(pp, a + in, d1 + in, L, sx.data(), dx.data(), ph0.data(), ph1.data(), low.data() + out);
    synthesise_row(pp, d2 + in, d3 + in, L, sx.data(), dx.data(), ph0.data(), ph1.data(), high.data() + out);
  }
  std::vector<const float*> rows;
  std::vector<float> taps;
  for (int n = 0; n < 2 * L; ++n) {
    const Phase& ph = pp.phase[n % 2];
    const int m = n / 2;
    rows.clear();
    taps.clear();
    for (size_t i = 0; i < ph.s_tap.size(); ++i) {
      rows.push_back(low.data() + static_cast<size_t>(wrap(m + ph.s_offset[i], L)) * W);
      taps.push_back(ph.s_tap[i]);
    }
    for (size_t i = 0; i < ph.d_tap.size(); ++i) {
      rows.push_back(high.data() + static_cast<size_t>(wrap(m + ph.d_offset[i], L)) * W);
      taps.push_back(ph.d_tap[i]);
    }
    float* y = finer + static_cast<size_t>(n) * W;
    for (size_t i = 0; i < rows.size(); ++i) scaled_add(taps[i], rows[i], W, i == 0, y);
  }
}

std::vector<double> predicted_gains(Wavelet wavelet, int M, int levels, int finest_level,
                                    const std::vector<CodedBandInfo>& order) {
  require(M > 0 && levels >= 1 && levels < 30 && (M >> levels) >= 1 && ((M >> levels) << levels) == M,
          "detail prediction: M must be divisible by 2^J");
  std::vector<double> out;
  out.reserve(order.size());
  for (const CodedBandInfo& b : order) {
    require(b.level >= 1 && b.level <= levels, "detail prediction: band level outside 1..J");
    const double lo = energy_1d(wavelet, M, b.level, finest_level, false);
    const double hi = energy_1d(wavelet, M, b.level, finest_level, true);
    switch (b.kind) {
      case BandKind::kApproximation: out.push_back(lo * lo); break;
      case BandKind::kDetail1:
      case BandKind::kDetail2: out.push_back(lo * hi); break;
      case BandKind::kDetail3: out.push_back(hi * hi); break;
    }
  }
  return out;
}

}  // namespace fwvr::coding
