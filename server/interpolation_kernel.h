#pragma once
// Interpolation kernels for slice extraction in Fourier space.
//
// A kernel k of width W (taps per axis) interpolates the DFT F[n] at a
// non-integer index kappa as sum_n k(kappa - n) F[n], separably in 3-D. In the
// spatial domain this multiplies the periodically replicated (padded) volume by
// khat(x / P), the kernel's continuous inverse Fourier transform
//   khat(t) = integral k(q) exp(2 pi i q t) dq,   t = x / P in [-1/2, 1/2),
// which causes dishing (khat not flat over the object) and aliasing (khat's side
// lobes over the replicas). Premultiplication divides the volume by khat before
// the 3-D FFT, once, in preprocessing.
//
// Kernels (names accepted by parse_kernel):
//   nearest            W = 1
//   linear, trilinear  W = 2, tent
//   cubic, tricubic    W = 4, Keys' cubic convolution with a = -0.5: our reading of
//                      the paper's "cubic spline" interpolation (an interpolating
//                      4-tap cubic; the paper cites Keys [18] and uses no prefilter)
//   bspline            W = 4, cubic B-spline with its interpolation prefilter
//                      (applied in preprocessing as an exact spatial weight)
//   kb4 .. kb8         Kaiser-Bessel I0(beta sqrt(1 - (2q/W)^2)) of width W,
//                      beta from the oversampling sigma = P / N (Beatty et al.
//                      2005): beta = pi sqrt((W / sigma)^2 (sigma - 1/2)^2 - 0.8),
//                      2.31 W at sigma = 2, 1.77 W at the paper's 20 % padding;
//                      premultiplied by default
//   es4 .. es8         exponential of semicircle exp(beta (sqrt(1 - (2q/W)^2) - 1)),
//                      beta = 0.97 pi (1 - 1 / (2 sigma)) W (FINUFFT's rule for
//                      sigma != 2), premultiplied by default
//                      Tuning beta to the padding matters: at 20 % padding the
//                      sigma = 2 shapes put the first replica inside khat's main
//                      lobe; with the tuned beta the direct-DFT oracle error
//                      (tests/server/slice_extractor_test.cpp, 24^3, pad 0.2)
//                      of kb6 drops from 1.1e-2 to 3.5e-4, of kb8 from 2.7e-3
//                      to 2.0e-5.
//                      KB and ES minus their value at |q| = W/2 (the pedestal,
//                      1/I0(beta) resp. e^-beta of the peak): so they are
//                      continuous and zero at the support edge, and a sample on
//                      the grid (whose last tap sits on q = -W/2) sees a
//                      symmetric kernel.
// Suffix "+pre" / "-pre" turns premultiplication on / off ("cubic+pre").
//
// Normalisation: every kernel has unit integral, khat(0) = 1 (Kaiser-Bessel and
// ES are divided by their integral), so without premultiplication the centre
// of the object keeps its intensity and dishing is 1 - khat(t).
//
// Nearest, linear, cubic and the prefiltered B-spline interpolate (on the
// integer grid they return F[n] exactly). Kaiser-Bessel and ES do not: on the
// grid they return the DFT of f(x) w(x) D(x / P) with w the spatial weight and
// D(t) = sum_n k(n) cos(2 pi n t) = sum_j khat(t + j), so premultiplied by
// 1 / khat they are exact only up to the aliased tails sum_{j != 0} khat(t + j).

#include <string>
#include <vector>

namespace fwvr {

enum class KernelType { kNearest, kTrilinear, kTricubic, kBspline, kKaiserBessel, kExpSemicircle };

// The programs' default kernel (fwvr-render --interp, fwvr-server --kernel,
// hence the viewer's): the cheapest per view whose ghosts are invisible,
// peak ghost < 1e-3 of the object's maximum at the default 20 % padding
// (docs/results.md, "The default method"). The paper's cubic stays one flag
// away (--interp cubic).
inline constexpr const char* kDefaultKernelName = "es6";

struct KernelSpec {
  KernelType type = KernelType::kTricubic;
  int width = 4;             // taps per axis W
  bool premultiply = false;  // divide the volume by khat in preprocessing
  // Oversampling sigma = P / N the Kaiser-Bessel and ES shapes are tuned for
  // (their beta, see kernel_beta); 0 = the spectrum's own (Spectrum::build and
  // extract_slice fill it in), 2 when used alone. Ignored by the other kernels.
  double oversampling = 0;
};

// Parses a kernel name (see above). Throws fwvr::Error listing the valid names.
KernelSpec parse_kernel(const std::string& name);
// Canonical name, e.g. "cubic", "kb6", "linear+pre".
std::string kernel_name(const KernelSpec& kernel);
// Every accepted base name, for --help and the protocol's dataset info.
std::vector<std::string> kernel_names();
// Throws fwvr::Error when `kernel` is not one parse_kernel can produce (a
// width that does not belong to its type).
void check_kernel(const KernelSpec& kernel);

// beta of a Kaiser-Bessel or ES kernel (0 for the others), from its width and
// oversampling (0 taken as 2).
double kernel_beta(const KernelSpec& kernel);

// 1-D kernel value at offset q (index units), zero for |q| >= W/2.
double kernel_value(const KernelSpec& kernel, double q);
// khat(t), t = x / P; real because every kernel is even. Closed form for
// nearest (sinc), linear (sinc^2), bspline (sinc^4) and Kaiser-Bessel
// (W sinh(sqrt(beta^2 - (pi W t)^2)) / sqrt(...) - W sinc(W t), normalised);
// Gauss-Legendre quadrature for Keys (16 nodes per unit interval, exact for
// the polynomial pieces up to the cosine's truncation, ~1e-15) and ES
// (substitution q = W/2 sin(theta), which removes the square-root edge).
double kernel_transfer(const KernelSpec& kernel, double t);

// The spatial weight w(t), t = x / P, that preprocessing multiplies the
// padded volume by, per axis: 1, times 3 / (2 + cos(2 pi t)) for the B-spline
// (its prefilter on the periodic grid), divided by khat(t) when premultiplied.
// Throws fwvr::Error if khat(t) <= 1e-6 (premultiplication undefined).
double spatial_weight(const KernelSpec& kernel, double t);
// True when both kernels need the same spatial weight (then one spectrum
// serves both: e.g. nearest, linear and cubic without premultiplication).
bool same_spatial_weight(const KernelSpec& a, const KernelSpec& b);

// Per-sample tap weights as polynomials in the fractional offset. For a
// sample at index kappa: a = kappa - W/2, n0 = floor(a) + 1, delta = a - floor(a)
// in [0, 1); tap j (0 <= j < W) is grid index n0 + j with weight
//   k(delta + W/2 - 1 - j) = sum_d coef[d * W + j] z^d,   z = 2 delta - 1.
// Exact (degree 0, 1, 3: the kernel's own) for nearest, linear, cubic and
// B-spline; interpolation of degree
// W + 4 at Chebyshev-Lobatto nodes for Kaiser-Bessel and ES (exact at
// delta = 0 and 1; inside < 1e-6 of k(0) for KB, ~0.3 e^-beta for ES, whose
// square-root edge limits the fit; checked by a test).
struct TapPolynomials {
  int width = 0;
  int degree = 0;
  std::vector<float> coef;  // (degree + 1) * width
  // Writes the W weights for fractional offset delta.
  void evaluate(float delta, float* weights) const {
    const float z = 2.f * delta - 1.f;
    for (int j = 0; j < width; ++j) weights[j] = coef[static_cast<size_t>(degree) * width + j];
    for (int d = degree - 1; d >= 0; --d)
      for (int j = 0; j < width; ++j) weights[j] = weights[j] * z + coef[static_cast<size_t>(d) * width + j];
  }
};
TapPolynomials make_tap_polynomials(const KernelSpec& kernel);

}  // namespace fwvr
