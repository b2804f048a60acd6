#include "bench/baselines/wavelet_splatting.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <complex>
#include <limits>
#include <numbers>

#include "common/error.h"
#include "common/fft.h"
#include "common/parallel.h"
#include "common/timing.h"

namespace fwvr {
namespace {

using Clock = std::chrono::steady_clock;
using cdouble = std::complex<double>;


int floor_div(int a, int b) { return a >= 0 ? a / b : -((-a + b - 1) / b); }
int ceil_div(int a, int b) { return -floor_div(-a, b); }

int last_tap(const Filter1D& f) { return f.first + static_cast<int>(f.taps.size()) - 1; }

// Synthesis scaling function of the supported wavelets: support [a, b] and
// the FT of the uncentred phi (cycles): Haar box [0, 1], e^{-i pi xi} sinc(xi);
// spline2 hat N_2 on [-1, 1], sinc^2(xi).
struct ScalingModel {
  double support_lo, support_hi;
  bool box;  // Haar
};

ScalingModel scaling_model(Wavelet w) {
  switch (w) {
    case Wavelet::kHaar: return {0.0, 1.0, true};
    case Wavelet::kSpline2: return {-1.0, 1.0, false};
    default: break;
  }
  throw Error("wavelet splatting supports haar and spline2 only (analytic phi^), got " +
              wavelet_name(w));
}

double sinc(double x) {
  if (std::abs(x) < 1e-8) return 1.0 - (std::numbers::pi * x) * (std::numbers::pi * x) / 6.0;
  const double px = std::numbers::pi * x;
  return std::sin(px) / px;
}

cdouble phi_hat_raw(const ScalingModel& m, double xi) {
  if (m.box) return std::polar(sinc(xi), -std::numbers::pi * xi);
  const double s = sinc(xi);
  return {s * s, 0.0};
}

// The 1-D basis pieces of one wavelet: centres, support widths, and the
// centred FTs beta^_0 (phi) and beta^_1 (psi), see the header.
struct BasisModel {
  ScalingModel phi;
  Filter1D g;           // synthesis high-pass taps
  double offset = 0;    // o = centre of phi's support
  double centre[2]{};   // c: phi -> o, psi -> centre of psi's support
  double width[2]{};    // support widths of phi and psi (level-0 units)

  explicit BasisModel(Wavelet w) : phi(scaling_model(w)), g(filter_taps(w).g) {
    offset = 0.5 * (phi.support_lo + phi.support_hi);
    const double psi_lo = 0.5 * (g.first + phi.support_lo);
    const double psi_hi = 0.5 * (last_tap(g) + phi.support_hi);
    centre[0] = offset;
    centre[1] = 0.5 * (psi_lo + psi_hi);
    width[0] = phi.support_hi - phi.support_lo;
    width[1] = psi_hi - psi_lo;
  }

  // Centred FTs at xi (cycles per level unit): out[0] = phi^(xi) e^{2 pi i o xi},
  // out[1] = 2^{-1/2} G(xi/2) phi^(xi/2) e^{2 pi i c_psi xi}.
  void centred_hats(double xi, cdouble out[2]) const {
    const double two_pi = 2 * std::numbers::pi;
    out[0] = phi_hat_raw(phi, xi) * std::polar(1.0, two_pi * centre[0] * xi);
    cdouble gsym = 0;
    for (size_t i = 0; i < g.taps.size(); ++i)
      gsym += g.taps[i] * std::polar(1.0, -two_pi * (g.first + static_cast<int>(i)) * 0.5 * xi);
    out[1] = gsym * phi_hat_raw(phi, 0.5 * xi) * (1.0 / std::numbers::sqrt2) *
             std::polar(1.0, two_pi * centre[1] * xi);
  }
};

// Index range [lo, hi] (inclusive, global indices) of each axis of a level.
using AxisRanges = std::array<std::array<int, 2>, 3>;

std::array<size_t, 3> strides_of(const std::array<int, 3>& dims) {
  return {1, static_cast<size_t>(dims[0]), static_cast<size_t>(dims[0]) * dims[1]};
}

// Calls body(base) for every line along `axis` of a dims grid (base = index of
// the line's first element), lines spread over threads.
template <class Body>
void for_each_line(const std::array<int, 3>& dims, int axis, int threads, Body body) {
  const int a1 = axis == 0 ? 1 : 0, a2 = axis == 2 ? 1 : 2;
  const auto st = strides_of(dims);
  const int lines = dims[a1] * dims[a2];
  parallel_for(0, lines, [&](int lo, int hi) {
    for (int l = lo; l < hi; ++l) {
      const int i1 = l % dims[a1], i2 = l / dims[a1];
      body(static_cast<size_t>(i1) * st[a1] + static_cast<size_t>(i2) * st[a2]);
    }
  }, threads, 16);
}

// One analysis step along `axis`: low[n] = sum_m h~[m] x[2n + m], high[n] =
// sum_m g~[m] x[2n + m] on the common output range [ceil((lo - m1)/2),
// floor((hi - m0)/2)] (m0, m1 the extreme taps of both filters): every
// output the zero-extended input reaches. Sums in double.
void analyse_axis(const DwtGrid& in, int axis, const Filter1D& fl, const Filter1D& fh,
                  DwtGrid& low, DwtGrid& high, int threads) {
  const int lo = in.origin[axis], hi = in.origin[axis] + in.dims[axis] - 1;
  const int m0 = std::min(fl.first, fh.first), m1 = std::max(last_tap(fl), last_tap(fh));
  const int nlo = ceil_div(lo - m1, 2), nhi = floor_div(hi - m0, 2);
  for (DwtGrid* g : {&low, &high}) {
    g->origin = in.origin;
    g->dims = in.dims;
    g->origin[axis] = nlo;
    g->dims[axis] = nhi - nlo + 1;
    g->data.assign(g->count(), 0.f);
  }
  const auto sin = strides_of(in.dims), sout = strides_of(low.dims);
  const int nin = in.dims[axis], nout = low.dims[axis];
  const int base = 2 * nlo + m0;                 // global index of buf[0]
  const int buf_len = 2 * nhi + m1 - base + 1;
  const int a1 = axis == 0 ? 1 : 0, a2 = axis == 2 ? 1 : 2;
  const int lines = in.dims[a1] * in.dims[a2];
  parallel_for(0, lines, [&](int lo_l, int hi_l) {
    std::vector<double> buf(buf_len, 0.0);
    for (int l = lo_l; l < hi_l; ++l) {
      const int i1 = l % in.dims[a1], i2 = l / in.dims[a1];
      const size_t bin = i1 * sin[a1] + i2 * sin[a2];
      const size_t bout = i1 * sout[a1] + i2 * sout[a2];
      for (int p = 0; p < nin; ++p) buf[lo - base + p] = in.data[bin + p * sin[axis]];
      for (int n = 0; n < nout; ++n) {
        const int g0 = 2 * (nlo + n) - base;  // buf index of global 2n
        double sl = 0, sh = 0;
        for (size_t i = 0; i < fl.taps.size(); ++i) sl += fl.taps[i] * buf[g0 + fl.first + i];
        for (size_t i = 0; i < fh.taps.size(); ++i) sh += fh.taps[i] * buf[g0 + fh.first + i];
        low.data[bout + n * sout[axis]] = static_cast<float>(sl);
        high.data[bout + n * sout[axis]] = static_cast<float>(sh);
      }
    }
  }, threads, 16);
}

// One synthesis step along `axis`: x[m] = sum_n low[n] h[m - 2n] + high[n] g[m - 2n]
// for global m in [lo, hi]. low and high share their grid.
DwtGrid synthesise_axis(const DwtGrid& low, const DwtGrid& high, int axis, const Filter1D& fl,
                        const Filter1D& fh, int lo, int hi, int threads) {
  DwtGrid out;
  out.origin = low.origin;
  out.dims = low.dims;
  out.origin[axis] = lo;
  out.dims[axis] = hi - lo + 1;
  out.data.assign(out.count(), 0.f);
  const auto sin = strides_of(low.dims), sout = strides_of(out.dims);
  const int nlo = low.origin[axis], nin = low.dims[axis];
  const int base = 2 * nlo + std::min(fl.first, fh.first);
  const int buf_len = 2 * (nlo + nin - 1) + std::max(last_tap(fl), last_tap(fh)) - base + 1;
  const int a1 = axis == 0 ? 1 : 0, a2 = axis == 2 ? 1 : 2;
  const int lines = low.dims[a1] * low.dims[a2];
  parallel_for(0, lines, [&](int lo_l, int hi_l) {
    std::vector<double> buf(buf_len);
    for (int l = lo_l; l < hi_l; ++l) {
      std::fill(buf.begin(), buf.end(), 0.0);
      const int i1 = l % low.dims[a1], i2 = l / low.dims[a1];
      const size_t bin = i1 * sin[a1] + i2 * sin[a2];
      const size_t bout = i1 * sout[a1] + i2 * sout[a2];
      for (int n = 0; n < nin; ++n) {
        const double a = low.data[bin + n * sin[axis]], d = high.data[bin + n * sin[axis]];
        const int g0 = 2 * (nlo + n) - base;
        for (size_t i = 0; i < fl.taps.size(); ++i) buf[g0 + fl.first + i] += a * fl.taps[i];
        for (size_t i = 0; i < fh.taps.size(); ++i) buf[g0 + fh.first + i] += d * fh.taps[i];
      }
      for (int m = lo; m <= hi; ++m) {
        const int b = m - base;
        out.data[bout + (m - lo) * sout[axis]] =
            (b >= 0 && b < buf_len) ? static_cast<float>(buf[b]) : 0.f;
      }
    }
  }, threads, 16);
  return out;
}

// Global index ranges of every level 0..J (level 0: the volume's grid).
std::vector<AxisRanges> level_ranges(const std::array<int, 3>& dims, const FilterTaps& taps, int levels) {
  const int m0 = std::min(taps.h_dual.first, taps.g_dual.first);
  const int m1 = std::max(last_tap(taps.h_dual), last_tap(taps.g_dual));
  std::vector<AxisRanges> r(levels + 1);
  for (int a = 0; a < 3; ++a) r[0][a] = {0, dims[a] - 1};
  for (int j = 1; j <= levels; ++j)
    for (int a = 0; a < 3; ++a)
      r[j][a] = {ceil_div(r[j - 1][a][0] - m1, 2), floor_div(r[j - 1][a][1] - m0, 2)};
  return r;
}

}  // namespace

DwtPyramid wavelet_decompose_3d(const Volume& volume, Wavelet wavelet, int levels, int dual_taps,
                                int threads) {
  scaling_model(wavelet);  // refuses cdf97
  require(levels >= 1 && levels <= 10, "wavelet splatting: levels must be in [1, 10], got " +
                                           std::to_string(levels));
  require(volume.voxel_count() > 0 && volume.data.size() == volume.voxel_count(),
          "wavelet splatting: empty or inconsistent volume");
  const FilterTaps taps = filter_taps(wavelet, dual_taps);
  DwtPyramid p;
  p.wavelet = wavelet;
  p.levels = levels;
  p.dual_taps = dual_taps;
  p.volume_dims = volume.dims;
  DwtGrid a;
  a.dims = volume.dims;
  a.data = volume.data;
  for (int j = 1; j <= levels; ++j) {
    // x, then y, then z; band index b = bx + 2 by + 4 bz.
    std::array<DwtGrid, 2> x;
    analyse_axis(a, 0, taps.h_dual, taps.g_dual, x[0], x[1], threads);
    std::array<DwtGrid, 4> xy;
    for (int bx = 0; bx < 2; ++bx) analyse_axis(x[bx], 1, taps.h_dual, taps.g_dual, xy[bx], xy[bx + 2], threads);
    std::array<DwtGrid, 8> xyz;
    for (int b = 0; b < 4; ++b) analyse_axis(xy[b], 2, taps.h_dual, taps.g_dual, xyz[b], xyz[b + 4], threads);
    p.details.emplace_back();
    for (int b = 1; b < 8; ++b) p.details.back()[b - 1] = std::move(xyz[b]);
    a = std::move(xyz[0]);
  }
  p.approximation = std::move(a);
  return p;
}

std::vector<float> wavelet_reconstruct_3d(const DwtPyramid& p, int threads) {
  const FilterTaps taps = filter_taps(p.wavelet);
  const std::vector<AxisRanges> ranges = level_ranges(p.volume_dims, filter_taps(p.wavelet, p.dual_taps), p.levels);
  DwtGrid a = p.approximation;
  for (int j = p.levels; j >= 1; --j) {
    const auto& d = p.details[j - 1];
    auto band = [&](int b) -> const DwtGrid& { return b == 0 ? a : d[b - 1]; };
    const AxisRanges& r = ranges[j - 1];
    std::array<DwtGrid, 4> xy;
    for (int b = 0; b < 4; ++b)
      xy[b] = synthesise_axis(band(b), band(b + 4), 2, taps.h, taps.g, r[2][0], r[2][1], threads);
    std::array<DwtGrid, 2> x;
    for (int b = 0; b < 2; ++b)
      x[b] = synthesise_axis(xy[b], xy[b + 2], 1, taps.h, taps.g, r[1][0], r[1][1], threads);
    a = synthesise_axis(x[0], x[1], 0, taps.h, taps.g, r[0][0], r[0][1], threads);
  }
  return std::move(a.data);
}

float FootprintTables::at(int band, double q1, double q2) const {
  const double x = q1 / spacing + size / 2, y = q2 / spacing + size / 2;
  const int ix = static_cast<int>(std::floor(x)), iy = static_cast<int>(std::floor(y));
  if (ix < 0 || iy < 0 || ix + 1 >= size || iy + 1 >= size) return 0.f;
  const double fx = x - ix, fy = y - iy;
  const float* t = table[band].data();
  const auto T = [&](int r, int c) { return static_cast<double>(t[static_cast<size_t>(r) * size + c]); };
  return static_cast<float>((1 - fy) * ((1 - fx) * T(iy, ix) + fx * T(iy, ix + 1)) +
                            fy * ((1 - fx) * T(iy + 1, ix) + fx * T(iy + 1, ix + 1)));
}

WaveletSplatter::WaveletSplatter(const Volume& volume, const WaveletSplattingOptions& options)
    : options_(options), dims_(volume.dims), spacing_(volume.spacing) {
  require(options_.oversample >= 1 && (options_.oversample & (options_.oversample - 1)) == 0,
          "wavelet splatting: oversample must be a power of two, got " +
              std::to_string(options_.oversample));
  require(options_.zero_tolerance >= 0, "wavelet splatting: zero_tolerance must be >= 0");
  for (double s : spacing_)
    require(std::isfinite(s) && s > 0, "wavelet splatting: spacing must be positive");
  const auto t0 = Clock::now();
  const DwtPyramid p = wavelet_decompose_3d(volume, options_.wavelet, options_.levels,
                                            options_.dual_taps, options_.threads);
  const auto add = [&](const DwtGrid& g, int level, int band) {
    require(g.count() < static_cast<size_t>(std::numeric_limits<std::int32_t>::max()),
            "wavelet splatting: subband too large for 4-byte positions");
    SparseSubband s;
    s.level = level;
    s.band = band;
    s.origin = g.origin;
    s.dims = g.dims;
    const float tol = static_cast<float>(options_.zero_tolerance);
    for (size_t i = 0; i < g.data.size(); ++i)
      if (std::abs(g.data[i]) > tol) s.coefficients.push_back({g.data[i], static_cast<std::int32_t>(i)});
    s.coefficients.shrink_to_fit();
    subbands_.push_back(std::move(s));
  };
  add(p.approximation, p.levels, 0);
  for (int j = p.levels; j >= 1; --j)
    for (int b = 1; b < 8; ++b) add(p.details[j - 1][b - 1], j, b);
  preprocessing_ms_ = ms_since(t0);
}

size_t WaveletSplatter::nonzero_count() const {
  size_t n = 0;
  for (const auto& s : subbands_) n += s.coefficients.size();
  return n;
}

size_t WaveletSplatter::dense_count() const {
  size_t n = 0;
  for (const auto& s : subbands_) n += static_cast<size_t>(s.dims[0]) * s.dims[1] * s.dims[2];
  return n;
}

size_t WaveletSplatter::memory_bytes() const { return nonzero_count() * sizeof(SparseCoefficient); }

namespace {

// Oversampling actually used: at least 2^{J-1}, so that every level reads the
// table with an integer stride R_j = oversample / 2^{j-1}.
int effective_oversample(int oversample, int levels) { return std::max(oversample, 1 << (levels - 1)); }

}  // namespace

FootprintTables WaveletSplatter::footprints(const ViewBasis& basis, double pixel) const {
  require(std::isfinite(pixel) && pixel > 0, "wavelet splatting: pixel size must be positive");
  const BasisModel model(options_.wavelet);
  const int J = options_.levels;
  const int ov = effective_oversample(options_.oversample, J);
  FootprintTables ft;
  ft.levels = J;
  ft.spacing = std::ldexp(pixel, J - 1) / ov;  // delta
  const double scale = std::ldexp(1.0, J);     // 2^J
  const double uvec[3] = {basis.u.x, basis.u.y, basis.u.z};
  const double vvec[3] = {basis.v.x, basis.v.y, basis.v.z};
  double e_max = 0;
  for (int b = 0; b < 8; ++b) {
    double eu = 0, ev = 0;
    for (int i = 0; i < 3; ++i) {
      const double w = 0.5 * model.width[(b >> i) & 1] * scale * spacing_[i];
      eu += std::abs(uvec[i]) * w;
      ev += std::abs(vvec[i]) * w;
    }
    ft.half_extent[b] = {eu, ev};
    e_max = std::max(e_max, std::max(eu, ev));
  }
  // L: first power of two holding the support (2 e_max / delta samples) with a
  // 25 % + 8 sample guard against the periodic replicas of the inverse DFT.
  const int need = static_cast<int>(std::ceil(2.5 * e_max / ft.spacing)) + 8;
  int L = 16;
  while (L < need) L *= 2;
  ft.size = L;

  // Half-plane samples of b^ for all 8 bands (c2r input layout, row k2 in
  // [0, L) standing for k2 - L when >= L/2, column k1 in [0, L/2]), times
  // (-1)^{k1 + k2} so that table index n holds offset n - L/2, times (L delta)^-2.
  const int W = L / 2 + 1;
  std::array<AlignedVector<cfloat>, 8> half;
  for (auto& h : half) h.resize(static_cast<size_t>(L) * W);
  const double dw = 1.0 / (L * ft.spacing);  // frequency step (cycles per world unit)
  const double norm = dw * dw;
  for (int r = 0; r < L; ++r) {
    const int k2 = r < L / 2 ? r : r - L;
    for (int k1 = 0; k1 < W; ++k1) {
      cdouble f[3][2];
      for (int i = 0; i < 3; ++i) {
        const double wi = (k1 * uvec[i] + k2 * vvec[i]) * dw;
        model.centred_hats(scale * spacing_[i] * wi, f[i]);
        f[i][0] *= scale * spacing_[i];
        f[i][1] *= scale * spacing_[i];
      }
      double sign = ((k1 + k2) & 1) ? -norm : norm;
      if (options_.lanczos) sign *= sinc(2.0 * k1 / L) * sinc(2.0 * k2 / L);
      for (int b = 0; b < 8; ++b) {
        const cdouble v = f[0][b & 1] * f[1][(b >> 1) & 1] * f[2][(b >> 2) & 1] * sign;
        half[b][static_cast<size_t>(r) * W + k1] = cfloat(static_cast<float>(v.real()), static_cast<float>(v.imag()));
      }
    }
  }
  const FftPlan plan = FftPlan::c2r_2d(L, L, FftEffort::kEstimate);
  AlignedVector<float> out(static_cast<size_t>(L) * L);
  for (int b = 0; b < 8; ++b) {
    plan.execute_c2r(half[b].data(), out.data());
    // Zero the band-limit ringing outside the support's bounding box (+1 sample).
    const int ru = static_cast<int>(std::ceil(ft.half_extent[b][0] / ft.spacing)) + 1;
    const int rv = static_cast<int>(std::ceil(ft.half_extent[b][1] / ft.spacing)) + 1;
    ft.table[b].assign(out.begin(), out.end());
    for (int r = 0; r < L; ++r)
      for (int c = 0; c < L; ++c)
        if (std::abs(c - L / 2) > ru || std::abs(r - L / 2) > rv)
          ft.table[b][static_cast<size_t>(r) * L + c] = 0.f;
  }
  return ft;
}

SplatResult WaveletSplatter::render(const ViewBasis& basis, int size, double pixel, int threads) const {
  require(size >= 2 && size <= 8192 && size % 2 == 0,
          "wavelet splatting: image size must be even and in [2, 8192], got " + std::to_string(size));
  require(std::isfinite(pixel) && pixel > 0, "wavelet splatting: pixel size must be positive");
  if (threads < 0) threads = options_.threads;
  if (threads <= 0) threads = default_thread_count();
  SplatResult result;
  auto t0 = Clock::now();
  const FootprintTables ft = footprints(basis, pixel);
  result.footprint_ms = ms_since(t0);

  const BasisModel model(options_.wavelet);
  const int J = options_.levels, L = ft.size;
  const int ov = effective_oversample(options_.oversample, J);
  const double uvec[3] = {basis.u.x, basis.u.y, basis.u.z};
  const double vvec[3] = {basis.v.x, basis.v.y, basis.v.z};
  const size_t npix = static_cast<size_t>(size) * size;
  std::vector<float> acc(npix, 0.f);
  std::vector<std::vector<float>> partial(threads, std::vector<float>(npix, 0.f));

  size_t sb = 0;
  for (int stage = 0; stage <= J; ++stage) {
    t0 = Clock::now();
    const int level = stage == 0 ? J : J - stage + 1;
    SplatStage st;
    st.level = level;
    st.approximation = stage == 0;
    const size_t sb_end = stage == 0 ? 1 : sb + 7;
    for (; sb < sb_end; ++sb) {
      const SparseSubband& s = subbands_[sb];
      if (s.coefficients.empty()) continue;
      st.coefficients += s.coefficients.size();
      const int b = s.band;
      const int R = ov >> (level - 1);                       // table samples per pixel
      const double lambda = std::pow(2.0, -1.5 * level - (J - level));  // 2^{-3j/2} 2^{-(J-j)}
      const double step = std::ldexp(1.0, level);              // 2^j
      // Centre of coefficient k in pixels: cc = base_u + sum_i k_i step_u[i].
      double base_u = size / 2, base_v = size / 2, step_u[3], step_v[3];
      for (int i = 0; i < 3; ++i) {
        const double c = model.centre[(b >> i) & 1];
        const double t0i = step * (s.origin[i] + c) - model.offset - dims_[i] / 2;
        base_u += t0i * spacing_[i] * uvec[i] / pixel;
        base_v += t0i * spacing_[i] * vvec[i] / pixel;
        step_u[i] = step * spacing_[i] * uvec[i] / pixel;
        step_v[i] = step * spacing_[i] * vvec[i] / pixel;
      }
      const double shrink = std::ldexp(1.0, -(J - level));
      const double eu = ft.half_extent[b][0] * shrink / pixel, ev = ft.half_extent[b][1] * shrink / pixel;
      const float* T = ft.table[b].data();
      const int dx = s.dims[0], dy = s.dims[1];
      const int n = static_cast<int>(s.coefficients.size());
      parallel_for(0, threads, [&](int tlo, int thi) {
        for (int t = tlo; t < thi; ++t) {
          float* img = partial[t].data();
          const int c_lo = static_cast<int>(static_cast<long long>(n) * t / threads);
          const int c_hi = static_cast<int>(static_cast<long long>(n) * (t + 1) / threads);
          for (int ci = c_lo; ci < c_hi; ++ci) {
            const SparseCoefficient& co = s.coefficients[ci];
            const int p = co.position;
            const int kx = p % dx, rest = p / dx, ky = rest % dy, kz = rest / dy;
            const double cc = base_u + kx * step_u[0] + ky * step_u[1] + kz * step_u[2];
            const double rc = base_v + kx * step_v[0] + ky * step_v[1] + kz * step_v[2];
            const int c0 = std::max(0, static_cast<int>(std::ceil(cc - eu)));
            const int c1 = std::min(size - 1, static_cast<int>(std::floor(cc + eu)));
            const int r0 = std::max(0, static_cast<int>(std::ceil(rc - ev)));
            const int r1 = std::min(size - 1, static_cast<int>(std::floor(rc + ev)));
            if (c0 > c1 || r0 > r1) continue;
            // Table coordinate of pixel c: R (c - cc) + L/2; constant fraction.
            const double x0 = R * (c0 - cc) + L / 2, y0 = R * (r0 - rc) + L / 2;
            const int ix = static_cast<int>(std::floor(x0)), iy = static_cast<int>(std::floor(y0));
            const float fx = static_cast<float>(x0 - ix), fy = static_cast<float>(y0 - iy);
            const float a = static_cast<float>(co.value * lambda);
            const float w00 = a * (1 - fx) * (1 - fy), w01 = a * fx * (1 - fy);
            const float w10 = a * (1 - fx) * fy, w11 = a * fx * fy;
            const int nc = c1 - c0 + 1;
            for (int r = r0; r <= r1; ++r) {
              const float* t_row = T + static_cast<size_t>(iy + (r - r0) * R) * L + ix;
              const float* t_next = t_row + L;
              float* out = img + static_cast<size_t>(r) * size + c0;
              for (int m = 0; m < nc; ++m) {
                const int o = m * R;
                out[m] += w00 * t_row[o] + w01 * t_row[o + 1] + w10 * t_next[o] + w11 * t_next[o + 1];
              }
            }
          }
        }
      }, threads, 1);
    }
    // Fold the per-thread pictures into the cumulative image.
    for (auto& part : partial) {
      for (size_t i = 0; i < npix; ++i) acc[i] += part[i];
      std::fill(part.begin(), part.end(), 0.f);
    }
    st.image = Image(size, size);
    std::copy(acc.begin(), acc.end(), st.image.pixels.begin());
    st.ms = ms_since(t0);
    result.stages.push_back(std::move(st));
  }
  return result;
}

}  // namespace fwvr
