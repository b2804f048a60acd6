#include "server/fourier_wavelet_decomposition.h"

#include <vector>

#include "common/error.h"

namespace fwvr {
namespace {

// One level: A_j (size L) -> A_{j+1}, D1, D2, D3 (size L/2), with the level-j
// analysis filters conj(H~_M[2^j k]), conj(G~_M[2^j k]) (step = 2^j).
// Output (k1, k2), k1 in [0, L/4], k2 in [0, L/2), is
//   1/4 sum_{a,b} conj(F1[k1 + a L/2] F2[k2 + b L/2]) A_j[k1 + a L/2, k2 + b L/2],
// F1 along the column frequency k1 (u), F2 along the row frequency k2 (v).
void decompose_level(const HalfSpectrum& a, const FilterBank& bank, int step, HalfSpectrum& out_a,
                     HalfSpectrum& d1, HalfSpectrum& d2, HalfSpectrum& d3) {
  const int L = a.size(), lh = L / 2, width_out = lh / 2 + 1;
  std::vector<cfloat> hl(L), gl(L);
  for (int k = 0; k < L; ++k) {
    hl[k] = std::conj(bank.h_dual[static_cast<size_t>(k) * step]);
    gl[k] = std::conj(bank.g_dual[static_cast<size_t>(k) * step]);
  }
  std::vector<cfloat> xh(2 * width_out), xg(2 * width_out);
  for (int k2 = 0; k2 < lh; ++k2) {
    // Column pass for the two input rows r = k2 and k2 + L/2: x?_b[k1] = sum_a F1 . A.
    // a = 0 reads stored column k1 <= L/4; a = 1 reads column L/2 + k1, stored
    // for k1 = 0 and otherwise conj(A[L/2 - k1, (L - r) mod L]) (HalfSpectrum::full).
    for (int b = 0; b < 2; ++b) {
      const int r = k2 + b * lh;
      const cfloat* row = a.row(r);
      const cfloat* mirror = a.row((L - r) % L);
      cfloat* ph = xh.data() + b * width_out;
      cfloat* pg = xg.data() + b * width_out;
      ph[0] = mul(hl[0], row[0]) + mul(hl[lh], row[lh]);
      pg[0] = mul(gl[0], row[0]) + mul(gl[lh], row[lh]);
      for (int k1 = 1; k1 < width_out; ++k1) {
        const cfloat v0 = row[k1], v1 = std::conj(mirror[lh - k1]);
        ph[k1] = mul(hl[k1], v0) + mul(hl[k1 + lh], v1);
        pg[k1] = mul(gl[k1], v0) + mul(gl[k1 + lh], v1);
      }
    }
    // Row pass: combine b = 0, 1 with F2 at k2, k2 + L/2, and the 1/4 of D.
    const cfloat h0 = 0.25f * hl[k2], h1 = 0.25f * hl[k2 + lh];
    const cfloat g0 = 0.25f * gl[k2], g1 = 0.25f * gl[k2 + lh];
    cfloat* oa = out_a.row(k2);
    cfloat* o1 = d1.row(k2);
    cfloat* o2 = d2.row(k2);
    cfloat* o3 = d3.row(k2);
    const cfloat* xh0 = xh.data();
    const cfloat* xh1 = xh.data() + width_out;
    const cfloat* xg0 = xg.data();
    const cfloat* xg1 = xg.data() + width_out;
    for (int k1 = 0; k1 < width_out; ++k1) {
      oa[k1] = mul(h0, xh0[k1]) + mul(h1, xh1[k1]);  // H~ along u, H~ along v
      o1[k1] = mul(h0, xg0[k1]) + mul(h1, xg1[k1]);  // G~ along u, H~ along v
      o2[k1] = mul(g0, xh0[k1]) + mul(g1, xh1[k1]);  // H~ along u, G~ along v
      o3[k1] = mul(g0, xg0[k1]) + mul(g1, xg1[k1]);  // G~ along both
    }
  }
}

}  // namespace

WaveletBands fourier_wavelet_decompose(const HalfSpectrum& a0, const FilterBank& bank, int levels) {
  const int M = bank.size;
  require(a0.size() == M, "wavelet decomposition: slice size " + std::to_string(a0.size()) +
                              " does not match the filter bank size " + std::to_string(M));
  require(bank.h_dual.size() == static_cast<size_t>(M) && bank.g_dual.size() == static_cast<size_t>(M),
          "wavelet decomposition: filter bank tables are not of length M");
  check_levels(bank.wavelet, M, levels);
  WaveletBands out;
  out.wavelet = bank.wavelet;
  out.size = M;
  out.levels = levels;
  out.details.resize(levels);
  // Level 0 reads a0 in place; each level's A feeds the next.
  HalfSpectrum current;
  for (int j = 0; j < levels; ++j) {
    const HalfSpectrum& in = j == 0 ? a0 : current;
    const int lh = in.size() / 2;
    HalfSpectrum next(lh);
    auto& d = out.details[j];
    d = {HalfSpectrum(lh), HalfSpectrum(lh), HalfSpectrum(lh)};
    decompose_level(in, bank, 1 << j, next, d[0], d[1], d[2]);
    current = std::move(next);
  }
  if (levels == 0) current = a0;
  out.approximation = std::move(current);
  return out;
}

}  // namespace fwvr
