#include "server/slice_extractor.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "common/error.h"
#include "common/parallel.h"

namespace fwvr {
namespace {

using v4f = float __attribute__((vector_size(16)));
using v4i = int32_t __attribute__((vector_size(16)));
using v4u = uint32_t __attribute__((vector_size(16)));
using v4s = int16_t __attribute__((vector_size(8)));
using v4h = uint16_t __attribute__((vector_size(8)));

constexpr int kGhost = Spectrum::Impl::kGhost;
constexpr int kTile = 16;

// Everything a sample needs, hoisted out of the loops.
struct Context {
  const Spectrum::Impl* s = nullptr;
  double px = 0, py = 0, pz = 0, ipx = 0, ipy = 0, ipz = 0;
  double half_width = 0;
  const int* yo = nullptr;  // y_offset + G: yo[n] for n in [-G, P_y + G]
  const int* zo = nullptr;
  const float* coef = nullptr;
  int degree = 0;
  float scale = 1, offset = 0;
  // Band limit (SliceRequest::band_limit): samples with |kappa_i| > half_cell[i]
  // in any axis are zero and never gathered.
  bool band_limit = false;
  double half_cell[3] = {0, 0, 0};
};

Context make_context(const Spectrum& spectrum, const TapPolynomials& poly) {
  const auto& m = spectrum.impl();
  Context c;
  c.s = &m;
  c.px = m.padded[0];
  c.py = m.padded[1];
  c.pz = m.padded[2];
  c.ipx = 1.0 / c.px;
  c.ipy = 1.0 / c.py;
  c.ipz = 1.0 / c.pz;
  c.half_width = 0.5 * poly.width;
  c.yo = m.y_offset.data() + kGhost;
  c.zo = m.z_offset.data() + kGhost;
  c.coef = poly.coef.data();
  c.degree = poly.degree;
  c.scale = m.scale;
  c.offset = m.offset;
  return c;
}

// Tap weights of the three axes at once (Horner of degree D, see
// TapPolynomials), interleaved so the three dependency chains overlap.
template <int W, int D>
inline void eval_taps3(const Context& c, float dx, float dy, float dz, float* wx, float* wy, float* wz) {
  const float zx = 2.f * dx - 1.f, zy = 2.f * dy - 1.f, zz = 2.f * dz - 1.f;
  const float* k = c.coef + static_cast<size_t>(D) * W;
  for (int j = 0; j < W; ++j) wx[j] = wy[j] = wz[j] = k[j];
  for (int d = D - 1; d >= 0; --d) {
    k -= W;
    for (int j = 0; j < W; ++j) {
      wx[j] = wx[j] * zx + k[j];
      wy[j] = wy[j] * zy + k[j];
      wz[j] = wz[j] * zz + k[j];
    }
  }
}

// Loads two complex values (4 components) of the stored row as floats.
template <SpectrumStorage S>
inline v4f load2(const Context& c, size_t e) {
  if constexpr (S == SpectrumStorage::kFloat32) {
    v4f v;
    std::memcpy(&v, c.s->f32.data() + e, sizeof v);
    return v;
  } else if constexpr (S == SpectrumStorage::kInt16) {
    v4s q;
    std::memcpy(&q, c.s->i16.data() + 2 * e, sizeof q);
    return __builtin_convertvector(q, v4f);
  } else {
    // half -> float without tables: magnitude bits << 13 give the float
    // 2^-112 * |h| (exact for normals and subnormals), sign bit to bit 31; the
    // 2^112 is folded into the x weights by the caller.
    v4h h;
    std::memcpy(&h, c.s->f16.data() + 2 * e, sizeof h);
    const v4u u = __builtin_convertvector(h, v4u);
    const v4u bits = ((u & 0x7fffu) << 13) | ((u & 0x8000u) << 16);
    v4f f;
    std::memcpy(&f, &bits, sizeof f);
    return f;
  }
}

// Tap positions and weights of one sample (kappa already mirrored to kx >= 0).
template <int W>
struct Taps {
  static constexpr int kPairs = (W + 1) / 2;  // x taps in pairs (odd W: one zero-weight tap, a ghost read)
  int x0;                                      // stored column of the first x tap
  int yo[W], zo[W];                            // row offsets of the y and z taps
  float wx[2 * kPairs], wy[W], wz[W];
  bool mirrored;                               // result is conj(F(-kappa))
  bool outside;                                // beyond the band limit: the sample is zero
};

// Wraps kappa (x into [-P_x/2, P_x/2), mirrored to kx >= 0 by F(k) = conj(F(-k)),
// y and z into [0, P)), then tap n0 = floor(kappa - W/2) + 1 and weights.
template <int W, int D>
inline void prepare(const Context& c, double kx, double ky, double kz, Taps<W>& t) {
  kx -= c.px * std::floor(kx * c.ipx + 0.5);
  t.mirrored = kx < 0;
  if (t.mirrored) {
    kx = -kx;
    ky = -ky;
    kz = -kz;
  }
  ky -= c.py * std::floor(ky * c.ipy);
  kz -= c.pz * std::floor(kz * c.ipz);
  const double ax = kx - c.half_width, ay = ky - c.half_width, az = kz - c.half_width;
  const double fx = std::floor(ax), fy = std::floor(ay), fz = std::floor(az);
  eval_taps3<W, D>(c, static_cast<float>(ax - fx), static_cast<float>(ay - fy), static_cast<float>(az - fz),
                    t.wx, t.wy, t.wz);
  if constexpr (W % 2 == 1) t.wx[W] = 0.f;
  t.x0 = static_cast<int>(fx) + 1 + kGhost;
  const int* yo = c.yo + static_cast<int>(fy) + 1;
  const int* zo = c.zo + static_cast<int>(fz) + 1;
  for (int j = 0; j < W; ++j) {
    t.yo[j] = yo[j];
    t.zo[j] = zo[j];
  }
}

// Asks for the cache lines of a prepared sample's W^2 tap rows.
template <int W, SpectrumStorage S>
inline void prefetch(const Context& c, const Taps<W>& t) {
  constexpr size_t kBytes = S == SpectrumStorage::kFloat32 ? sizeof(cfloat) : 4;
  const char* base = S == SpectrumStorage::kFloat32 ? reinterpret_cast<const char*>(c.s->f32.data())
                     : S == SpectrumStorage::kInt16 ? reinterpret_cast<const char*>(c.s->i16.data())
                                                    : reinterpret_cast<const char*>(c.s->f16.data());
  for (int iz = 0; iz < W; ++iz)
    for (int iy = 0; iy < W; ++iy) {
      const char* p = base + (static_cast<size_t>(t.zo[iz]) + t.yo[iy] + t.x0) * kBytes;
      __builtin_prefetch(p);
      if constexpr (W * kBytes > 32) __builtin_prefetch(p + W * kBytes - 1);
    }
}

// The W^3 gather of a prepared sample on storage S.
template <int W, SpectrumStorage S>
inline cfloat gather(const Context& c, const Taps<W>& t) {
  constexpr int kPairs = Taps<W>::kPairs;
  constexpr float kHalfFix = 0x1p112f;
  v4f wv[kPairs];
  for (int p = 0; p < kPairs; ++p) {
    float a = t.wx[2 * p], b = t.wx[2 * p + 1];
    if constexpr (S == SpectrumStorage::kHalf) {
      a *= kHalfFix;
      b *= kHalfFix;
    }
    wv[p] = v4f{a, a, b, b};
  }
  v4f acc = {0, 0, 0, 0};
  for (int iz = 0; iz < W; ++iz) {
    v4f accz = {0, 0, 0, 0};
    const size_t bz = static_cast<size_t>(t.zo[iz]) + t.x0;
    for (int iy = 0; iy < W; ++iy) {
      const size_t e = bz + t.yo[iy];
      v4f row = wv[0] * load2<S>(c, e);
      for (int p = 1; p < kPairs; ++p) row += wv[p] * load2<S>(c, e + 2 * p);
      accz += t.wy[iy] * row;
    }
    acc += t.wz[iz] * accz;
  }
  float re = acc[0] + acc[2], im = acc[1] + acc[3];
  if constexpr (S == SpectrumStorage::kInt16) {
    // sum w (q scale + offset) = scale sum w q + offset sum w.
    float sx = 0, sy = 0, sz = 0;
    for (int j = 0; j < W; ++j) {
      sx += t.wx[j];
      sy += t.wy[j];
      sz += t.wz[j];
    }
    const float o = c.offset * sx * sy * sz;
    re = re * c.scale + o;
    im = im * c.scale + o;
  } else if constexpr (S == SpectrumStorage::kHalf) {
    re *= c.scale;
    im *= c.scale;
  }
  return t.mirrored ? cfloat(re, -im) : cfloat(re, im);
}

// F interpolated at kappa with a W-tap kernel on storage S.
template <int W, int D, SpectrumStorage S>
cfloat sample(const Context& c, double kx, double ky, double kz) {
  Taps<W> t;
  prepare<W, D>(c, kx, ky, kz, t);
  return gather<W, S>(c, t);
}

// Samples tile rows [lo, hi) into raw: raw[(m2 + M/2) * (M/2 + 1) + m1] for
// m1 in [0, M/2], m2 in [-M/2, M/2]; kappa = m1 a + m2 b. Software pipeline
// over blocks (one tile row, <= kTile samples): the taps of block j are
// prepared and their rows prefetched while block j - 1 is gathered, so the
// cache misses of a block overlap the arithmetic of the previous one.
template <int W, int D, SpectrumStorage S>
void sample_tiles(const Context& c, int M, const double* a, const double* b, int lo, int hi,
                  cfloat* raw) {
  const int cols = M / 2 + 1, rows = M + 1;
  Taps<W> taps[2][kTile];
  cfloat* pending_out = nullptr;
  int pending_n = 0, slot = 0;
  auto flush = [&](int s) {
    for (int i = 0; i < pending_n; ++i)
      pending_out[i] = taps[s][i].outside ? cfloat(0.f, 0.f) : gather<W, S>(c, taps[s][i]);
  };
  for (int ty = lo; ty < hi; ++ty) {
    const int r0 = ty * kTile, r1 = std::min(rows, r0 + kTile);
    for (int c0 = 0; c0 < cols; c0 += kTile) {
      const int c1 = std::min(cols, c0 + kTile);
      for (int r = r0; r < r1; ++r) {
        const double m2 = r - M / 2;
        const double kx0 = m2 * b[0], ky0 = m2 * b[1], kz0 = m2 * b[2];
        for (int m1 = c0; m1 < c1; ++m1) {
          Taps<W>& t = taps[slot][m1 - c0];
          const double kx = kx0 + m1 * a[0], ky = ky0 + m1 * a[1], kz = kz0 + m1 * a[2];
          t.outside = c.band_limit && (std::abs(kx) > c.half_cell[0] || std::abs(ky) > c.half_cell[1] ||
                                       std::abs(kz) > c.half_cell[2]);
          if (t.outside) continue;
          prepare<W, D>(c, kx, ky, kz, t);
          prefetch<W, S>(c, t);
        }
        flush(slot ^ 1);
        pending_out = raw + static_cast<size_t>(r) * cols + c0;
        pending_n = c1 - c0;
        slot ^= 1;
      }
    }
  }
  flush(slot ^ 1);
}

using TileFn = void (*)(const Context&, int, const double*, const double*, int, int, cfloat*);
using SampleFn = cfloat (*)(const Context&, double, double, double);

// Instantiations by (width, polynomial degree), see make_tap_polynomials.
template <SpectrumStorage S>
void pick(int w, int degree, TileFn& tf, SampleFn& sf) {
#define FWVR_PICK(W, D)          \
  if (w == W && degree == D) {   \
    tf = sample_tiles<W, D, S>;  \
    sf = sample<W, D, S>;        \
    return;                      \
  }
  FWVR_PICK(1, 0) FWVR_PICK(2, 1) FWVR_PICK(4, 3) FWVR_PICK(4, 8) FWVR_PICK(5, 9) FWVR_PICK(6, 10)
  FWVR_PICK(7, 11) FWVR_PICK(8, 12)
#undef FWVR_PICK
  throw Error("slice extraction: no gather for kernel width " + std::to_string(w) + ", degree " +
              std::to_string(degree));
}

void pick(SpectrumStorage s, const TapPolynomials& poly, TileFn& tf, SampleFn& sf) {
  switch (s) {
    case SpectrumStorage::kFloat32: pick<SpectrumStorage::kFloat32>(poly.width, poly.degree, tf, sf); return;
    case SpectrumStorage::kInt16: pick<SpectrumStorage::kInt16>(poly.width, poly.degree, tf, sf); return;
    case SpectrumStorage::kHalf: pick<SpectrumStorage::kHalf>(poly.width, poly.degree, tf, sf); return;
  }
}

void check_supported(const Spectrum& spectrum, const KernelSpec& kernel) {
  require(spectrum.supports(kernel), "slice extraction: kernel " + kernel_name(kernel) +
                                         " is not supported by a spectrum built for " +
                                         kernel_name(spectrum.options().kernel) +
                                         " (its spatial weight or width differs)");
}

}  // namespace

cfloat sample_spectrum(const Spectrum& spectrum, const KernelSpec& kernel, double kx, double ky,
                       double kz) {
  check_supported(spectrum, kernel);
  require(std::isfinite(kx) && std::isfinite(ky) && std::isfinite(kz),
          "sample_spectrum: index must be finite");
  const TapPolynomials poly = make_tap_polynomials(spectrum.resolve(kernel));
  const Context c = make_context(spectrum, poly);
  TileFn tf = nullptr;
  SampleFn sf = nullptr;
  pick(spectrum.options().storage, poly, tf, sf);
  return sf(c, kx, ky, kz);
}

HalfSpectrum extract_slice(const Spectrum& spectrum, const SliceRequest& request, int threads) {
  const int M = request.size;
  require(M >= 2 && M % 2 == 0, "slice extraction: image size M must be even and >= 2, got " +
                                    std::to_string(M));
  require(M <= (1 << 15), "slice extraction: image size M = " + std::to_string(M) + " is over 32768");
  require(std::isfinite(request.pixel) && request.pixel > 0,
          "slice extraction: pixel size must be finite and > 0, got " + std::to_string(request.pixel));
  check_supported(spectrum, request.kernel);
  const Vec3 u = request.basis.u, v = request.basis.v;
  require(std::isfinite(norm(u)) && std::isfinite(norm(v)) && std::abs(norm(u) - 1) < 1e-6 &&
              std::abs(norm(v) - 1) < 1e-6 && std::abs(dot(u, v)) < 1e-6,
          "slice extraction: view basis u, v must be orthonormal (use make_view_basis)");

  const TapPolynomials poly = make_tap_polynomials(spectrum.resolve(request.kernel));
  Context c = make_context(spectrum, poly);
  TileFn tf = nullptr;
  SampleFn sf = nullptr;
  pick(spectrum.options().storage, poly, tf, sf);
  // The 1e-9 relative slack keeps the Nyquist planes of grid-aligned slices inside.
  c.band_limit = request.band_limit;
  for (int i = 0; i < 3; ++i) c.half_cell[i] = 0.5 * spectrum.padded_dims()[i] * (1 + 1e-9);

  // kappa_i = P_i s_i (m1 u_i + m2 v_i) / (M s) = m1 a_i + m2 b_i.
  const auto& P = spectrum.padded_dims();
  const auto& sp = spectrum.spacing();
  double a[3], b[3];
  for (int i = 0; i < 3; ++i) {
    const double f = P[i] * sp[i] / (M * request.pixel);
    a[i] = f * u[i];
    b[i] = f * v[i];
  }
  const int cols = M / 2 + 1, rows = M + 1;
  std::vector<cfloat> raw(static_cast<size_t>(rows) * cols);
  const int tile_rows = (rows + kTile - 1) / kTile;
  parallel_for(0, tile_rows, [&](int lo, int hi) { tf(c, M, a, b, lo, hi, raw.data()); }, threads);

  // Assemble A_0 = (sx sy sz / s^2) (-1)^(m1 + m2) S(m) with the Nyquist
  // averages; S(m) at raw[(m2 + M/2) * cols + m1].
  // Samples beyond the band limit are already zero in raw.
  auto S = [&](int m1, int m2) { return raw[static_cast<size_t>(m2 + M / 2) * cols + m1]; };
  const float scale = static_cast<float>(spectrum.voxel_volume() / (request.pixel * request.pixel));
  const int h = M / 2;
  HalfSpectrum out(M);
  parallel_for(0, M, [&](int lo, int hi) {
    for (int k2 = lo; k2 < hi; ++k2) {
      const int m2 = k2 < h ? k2 : k2 - M;
      cfloat* row = out.row(k2);
      for (int k1 = 0; k1 < h; ++k1) {
        const cfloat x = k2 == h ? 0.5f * (S(k1, h) + S(k1, -h)) : S(k1, m2);
        row[k1] = ((k1 + k2) & 1 ? -scale : scale) * x;
      }
      // Column m1 = -M/2: average of S(M/2, m2) and S(-M/2, m2) = conj(S(M/2, -m2)).
      // The corner (-M/2, -M/2) is its own partner: the average of S(-M/2, -M/2)
      // and S(M/2, M/2), i.e. Re S(M/2, M/2), as in the full complex array.
      const cfloat x = k2 == h ? cfloat(S(h, h).real(), 0.f) : 0.5f * (S(h, m2) + std::conj(S(h, -m2)));
      row[h] = ((h + k2) & 1 ? -scale : scale) * x;
    }
  }, threads, 16);
  // Column k1 = 0 is self-conjugate: S(0, m2) and S(0, -m2) were interpolated
  // separately (differences at float rounding); make them exact conjugates.
  for (int k2 = 0; k2 <= h; ++k2) {
    const int p = (M - k2) % M;
    const cfloat x = 0.5f * (out(0, k2) + std::conj(out(0, p)));
    out(0, k2) = x;
    out(0, p) = std::conj(x);
  }
  return out;
}

}  // namespace fwvr
