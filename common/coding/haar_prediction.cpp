#include "common/coding/haar_prediction.h"

#include <cmath>
#include <cstddef>

#include "common/error.h"

namespace fwvr::coding {
namespace {

// out[r][c] += sign * P_c(in)[r][c] = sign (in[r][c + 1] - in[r][c - 1]) / 8, c mod L.
void add_predict_c(const float* in, float* out, int L, float sign) {
  if (L == 1) return;  // s_n+1 = s_n-1: no prediction
  const float k = sign / 8.f;
  for (int r = 0; r < L; ++r) {
    const float* x = in + static_cast<size_t>(r) * L;
    float* y = out + static_cast<size_t>(r) * L;
    y[0] += k * (x[1] - x[L - 1]);
    for (int c = 1; c + 1 < L; ++c) y[c] += k * (x[c + 1] - x[c - 1]);
    y[L - 1] += k * (x[0] - x[L - 2]);
  }
}

// out[r][c] += sign * P_r(in)[r][c] = sign (in[r + 1][c] - in[r - 1][c]) / 8, r mod L.
void add_predict_r(const float* in, float* out, int L, float sign) {
  if (L == 1) return;  // (as above)
  const float k = sign / 8.f;
  for (int r = 0; r < L; ++r) {
    const float* up = in + static_cast<size_t>((r + L - 1) % L) * L;
    const float* down = in + static_cast<size_t>((r + 1) % L) * L;
    float* y = out + static_cast<size_t>(r) * L;
    for (int c = 0; c < L; ++c) y[c] += k * (down[c] - up[c]);
  }
}

// 1-D synthesis energy of a unit at level `level` (high: in d, else in s) of
// an M-long predicted Haar transform: d = d' - P(s) at every level from
// `level` down to `finest` on the way, then x_2n = (s + d)/sqrt2, x_2n+1 = (s - d)/sqrt2.
double energy_1d(int M, int level, int finest, bool high) {
  const int n = M >> level;
  std::vector<double> s(static_cast<size_t>(n), 0.0), d(static_cast<size_t>(n), 0.0);
  (high ? d : s)[0] = 1.0;
  for (int l = level; l >= 1; --l) {
    const int len = M >> l;
    if (len > 1 && l >= finest)
      for (int i = 0; i < len; ++i) d[i] -= (s[(i + 1) % len] - s[(i + len - 1) % len]) / 8.0;
    std::vector<double> x(2 * static_cast<size_t>(len));
    for (int i = 0; i < len; ++i) {
      x[2 * i] = (s[i] + d[i]) / std::sqrt(2.0);
      x[2 * i + 1] = (s[i] - d[i]) / std::sqrt(2.0);
    }
    s = std::move(x);
    d.assign(s.size(), 0.0);
  }
  double e = 0;
  for (double v : s) e += v * v;
  return e;
}

}  // namespace

void haar_predict_forward(const float* a, float* d1, float* d2, float* d3, int L) {
  // D3 first: it takes the unpredicted D2 and the predicted D1.
  add_predict_c(d2, d3, L, 1.f);
  add_predict_c(a, d1, L, 1.f);
  add_predict_r(a, d2, L, 1.f);
  add_predict_r(d1, d3, L, 1.f);
}

void haar_predict_inverse(const float* a, float* d1, float* d2, float* d3, int L) {
  add_predict_r(d1, d3, L, -1.f);  // with D1' (before D1 is restored)
  add_predict_c(a, d1, L, -1.f);
  add_predict_r(a, d2, L, -1.f);
  add_predict_c(d2, d3, L, -1.f);  // with D2 (restored)
}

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

std::vector<double> haar_predicted_gains(int M, int levels, int finest_level, const std::vector<CodedBandInfo>& order) {
  require(M > 0 && levels >= 1 && levels < 30 && (M >> levels) >= 1 && ((M >> levels) << levels) == M,
          "Haar prediction: M must be divisible by 2^J");
  std::vector<double> out;
  out.reserve(order.size());
  for (const CodedBandInfo& b : order) {
    require(b.level >= 1 && b.level <= levels, "Haar prediction: band level outside 1..J");
    const double lo = energy_1d(M, b.level, finest_level, false), hi = energy_1d(M, b.level, finest_level, true);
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
