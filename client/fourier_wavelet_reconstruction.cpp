#include "client/fourier_wavelet_reconstruction.h"

#include <algorithm>
#include <cassert>
#include <complex>

#include <immintrin.h>

#include "common/error.h"

namespace fwvr {
namespace {

// a[c] += s[c] f[c] over n complex values (interleaved re, im), the
// nonpyramidal add's inner loop. AVX2 + FMA: four complex per step,
// re = sr fr - si fi and im = sr fi + si fr by one fmaddsub of
// (sr, sr) * (fr, fi) with (si, si) * (fi, fr); chosen at run time (the
// project's baseline ISA is x86-64-v2). The scalar loop is the reference;
// the two differ by FMA's single rounding (tests compare the images to the
// pyramidal reconstruction with float tolerances).
void mac_scalar(float* a, const float* s, const float* f, int n) {
  for (int c = 0; c < n; ++c) {
    const float sr = s[2 * c], si = s[2 * c + 1], fr = f[2 * c], fi = f[2 * c + 1];
    a[2 * c] += sr * fr - si * fi;
    a[2 * c + 1] += sr * fi + si * fr;
  }
}

[[gnu::target("avx2,fma")]] void mac_avx2(float* a, const float* s, const float* f, int n) {
  int c = 0;
  for (; c + 4 <= n; c += 4) {
    const __m256 sv = _mm256_loadu_ps(s + 2 * c), fv = _mm256_loadu_ps(f + 2 * c);
    const __m256 sr = _mm256_moveldup_ps(sv), si = _mm256_movehdup_ps(sv);
    const __m256 fswap = _mm256_permute_ps(fv, 0xB1);  // (fi, fr)
    const __m256 prod = _mm256_fmaddsub_ps(sr, fv, _mm256_mul_ps(si, fswap));
    _mm256_storeu_ps(a + 2 * c, _mm256_add_ps(_mm256_loadu_ps(a + 2 * c), prod));
  }
  mac_scalar(a + 2 * c, s + 2 * c, f + 2 * c, n - c);
}

using MacFn = void (*)(float*, const float*, const float*, int);

MacFn pick_mac() {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") ? mac_avx2 : mac_scalar;
}

// Full row r of a half array (see HalfSpectrum::full): out[c] = X[c, r], c in [0, L).
void full_row(const HalfSpectrum& x, int r, cfloat* out) {
  const int L = x.size(), half = L / 2;
  const cfloat* row = x.row(r);
  for (int c = 0; c <= half; ++c) out[c] = row[c];
  const cfloat* mirror = x.row((L - r) % L);
  for (int c = half + 1; c < L; ++c) out[c] = std::conj(mirror[L - c]);
}

void require_band_size(const HalfSpectrum& band, int expected, const char* what, int level) {
  require(band.size() == expected, std::string("wavelet reconstruction: ") + what + " of level " +
                                       std::to_string(level) + " has size " + std::to_string(band.size()) +
                                       ", expected " + std::to_string(expected));
}

}  // namespace

HalfSpectrum reconstruct_pyramidal(const WaveletBands& bands, const FilterBank& bank) {
  const int M = bank.size;
  require(bands.size == M, "wavelet reconstruction: bands of size " + std::to_string(bands.size) +
                               " do not match the filter bank size " + std::to_string(M));
  require(bank.h.size() == static_cast<size_t>(M) && bank.g.size() == static_cast<size_t>(M),
          "wavelet reconstruction: filter bank tables are not of length M");
  check_levels(bank.wavelet, M, bands.levels);
  require(bands.details.size() == static_cast<size_t>(bands.levels),
          "wavelet reconstruction: detail level count does not match J");
  const int J = bands.levels;
  require_band_size(bands.approximation, M >> J, "approximation", J);
  HalfSpectrum current = bands.approximation;
  for (int j = J; j >= 1; --j) {
    const auto& d = bands.details[j - 1];
    for (const HalfSpectrum& b : d) require_band_size(b, M >> j, "detail band", j);
    const int lh = M >> j, L = 2 * lh, step = 1 << (j - 1);
    // Level j-1 synthesis filters H_M[2^(j-1) k], G_M[2^(j-1) k], k in [0, L).
    std::vector<cfloat> hl(L), gl(L);
    for (int k = 0; k < L; ++k) {
      hl[k] = bank.h[static_cast<size_t>(k) * step];
      gl[k] = bank.g[static_cast<size_t>(k) * step];
    }
    HalfSpectrum next(L);
    // Rows of the four bands at r = k2 mod L/2, widened by one (column L/2
    // of the output reads column 0 of the band: k1 mod L/2).
    std::vector<cfloat> ra(lh + 1), r1(lh + 1), r2(lh + 1), r3(lh + 1);
    for (int k2 = 0; k2 < L; ++k2) {
      const int r = k2 % lh;
      full_row(current, r, ra.data());
      full_row(d[0], r, r1.data());
      full_row(d[1], r, r2.data());
      full_row(d[2], r, r3.data());
      ra[lh] = ra[0], r1[lh] = r1[0], r2[lh] = r2[0], r3[lh] = r3[0];
      const cfloat fh = hl[k2], fg = gl[k2];
      cfloat* out = next.row(k2);
      for (int k1 = 0; k1 <= lh; ++k1) {
        const cfloat low = mul(fh, ra[k1]) + mul(fg, r2[k1]);   // H(k1) column: A and D2
        const cfloat high = mul(fh, r1[k1]) + mul(fg, r3[k1]);  // G(k1) column: D1 and D3
        out[k1] = mul(hl[k1], low) + mul(gl[k1], high);
      }
    }
    current = std::move(next);
  }
  return current;
}

NonpyramidalReconstructor::NonpyramidalReconstructor(const FilterBank& bank, int levels)
    : size_(bank.size), levels_(levels) {
  const int M = bank.size;
  check_levels(bank.wavelet, M, levels);
  require(bank.h.size() == static_cast<size_t>(M) && bank.g.size() == static_cast<size_t>(M),
          "wavelet reconstruction: filter bank tables are not of length M");
  // Products in double: Phi_j[k] = Phi_{j-1}[k] H_M[2^(j-1) k mod M],
  // Psi_j[k] = Phi_{j-1}[k] G_M[2^(j-1) k mod M].
  std::vector<std::vector<std::complex<double>>> phi_d(levels + 1, std::vector<std::complex<double>>(M, 1.0));
  phi_.assign(levels + 1, std::vector<cfloat>(M, cfloat(1.f, 0.f)));
  psi_.assign(levels + 1, std::vector<cfloat>());
  auto to_float = [](std::complex<double> z) { return cfloat(static_cast<float>(z.real()), static_cast<float>(z.imag())); };
  for (int j = 1; j <= levels; ++j) {
    psi_[j].resize(M);
    const long long step = 1LL << (j - 1);
    for (int k = 0; k < M; ++k) {
      const size_t idx = static_cast<size_t>((step * k) % M);
      const std::complex<double> prev = phi_d[j - 1][k];
      phi_d[j][k] = prev * std::complex<double>(bank.h[idx]);
      phi_[j][k] = to_float(phi_d[j][k]);
      psi_[j][k] = to_float(prev * std::complex<double>(bank.g[idx]));
    }
  }
}

const std::vector<cfloat>& NonpyramidalReconstructor::phi(int level) const {
  require(level >= 0 && level <= levels_, "Phi table level out of range: " + std::to_string(level));
  return phi_[level];
}

const std::vector<cfloat>& NonpyramidalReconstructor::psi(int level) const {
  require(level >= 1 && level <= levels_, "Psi table level out of range: " + std::to_string(level));
  return psi_[level];
}

void NonpyramidalReconstructor::add(HalfSpectrum& acc, int level, BandKind kind, const HalfSpectrum& band) const {
  const int M = size_;
  assert(static_cast<int>(kind) >= 0 && static_cast<int>(kind) <= 3);  // an enum value (checked at the wire)
  require(acc.size() == M, "wavelet reconstruction: accumulator size " + std::to_string(acc.size()) +
                               " does not match M = " + std::to_string(M));
  if (kind == BandKind::kApproximation)
    require(level == levels_, "wavelet reconstruction: the approximation must be of level J = " +
                                  std::to_string(levels_) + ", got " + std::to_string(level));
  else
    require(level >= 1 && level <= levels_, "wavelet reconstruction: detail level " + std::to_string(level) +
                                                " outside 1.." + std::to_string(levels_));
  const int L = M >> level;
  require_band_size(band, L, "band", level);

  const bool high_u = kind == BandKind::kDetail1 || kind == BandKind::kDetail3;
  const bool high_v = kind == BandKind::kDetail2 || kind == BandKind::kDetail3;
  const std::vector<cfloat>& f1 = high_u ? psi_[level] : phi_[level];
  const std::vector<cfloat>& f2 = high_v ? psi_[level] : phi_[level];
  const int half = M / 2;

  static const MacFn mac = pick_mac();
  std::vector<cfloat> scaled(L);
  const float* pf1 = reinterpret_cast<const float*>(f1.data());
  const int band_half = L / 2;
  for (int k2 = 0, r = 0; k2 < M; ++k2, r = (r + 1 == L) ? 0 : r + 1) {
    // scaled[c] = B[c, k2 mod L] F2[k2] over the full band row (c > L/2 from
    // conj(B[L - c, (L - r) mod L])); then acc[k1, k2] += scaled[k1 mod L] F1[k1].
    const cfloat f2v = f2[k2];
    const cfloat* brow = band.row(r);
    const cfloat* mirror = band.row(r == 0 ? 0 : L - r);
    for (int c = 0; c <= band_half; ++c) scaled[c] = mul(brow[c], f2v);
    for (int c = band_half + 1; c < L; ++c) scaled[c] = mul(std::conj(mirror[L - c]), f2v);
    const float* ps = reinterpret_cast<const float*>(scaled.data());
    float* pa = reinterpret_cast<float*>(acc.row(k2));
    for (int base = 0; base <= half; base += L) {
      const int n = std::min(L, half + 1 - base);
      mac(pa + 2 * base, ps, pf1 + 2 * base, n);
    }
  }
}

}  // namespace fwvr
