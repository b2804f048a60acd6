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
//   kb4 .. kb8         Kaiser-Bessel of width W, beta = 2.34 W (Beatty et al.
//                      for oversampling 2), premultiplied by default
//   es4 .. es8         exponential of semicircle exp(beta (sqrt(1 - (2q/W)^2) - 1)),
//                      beta = 2.30 W (FINUFFT), premultiplied by default
// Suffix "+pre" / "-pre" turns premultiplication on / off ("cubic+pre").

#include <string>
#include <vector>

namespace fwvr {

enum class KernelType { kNearest, kTrilinear, kTricubic, kBspline, kKaiserBessel, kExpSemicircle };

struct KernelSpec {
  KernelType type = KernelType::kTricubic;
  int width = 4;             // taps per axis W
  bool premultiply = false;  // divide the volume by khat in preprocessing
};

// Parses a kernel name (see above). Throws fwvr::Error listing the valid names.
KernelSpec parse_kernel(const std::string& name);
// Canonical name, e.g. "cubic", "kb6", "linear+pre".
std::string kernel_name(const KernelSpec& kernel);
// Every accepted base name, for --help and the protocol's dataset info.
std::vector<std::string> kernel_names();

// 1-D kernel value at offset q (index units), zero for |q| >= W/2.
double kernel_value(const KernelSpec& kernel, double q);
// khat(t), t = x / P; real because every kernel is even.
double kernel_transfer(const KernelSpec& kernel, double t);

}  // namespace fwvr
