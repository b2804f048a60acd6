#pragma once
// Slice extraction: samples the 3-D spectrum on the central plane of a view
// (Fourier projection-slice theorem) and returns A_0, the DFT of the M x M
// projection image, as a HalfSpectrum (common/half_spectrum.h):
//   A_0[m1, m2] = (sx sy sz / s^2) (-1)^(m1 + m2) F(kappa(m)),
//   kappa_i(m) = P_i s_i (m1 u_i + m2 v_i) / (M s),  m in [-M/2, M/2)^2,
// so that img = c2r(A_0) / M^2 is centred (pixel (M/2, M/2) on the axis) and in
// density x world length (pixel sum x s^2 = voxel sum x voxel volume).
// Only the Hermitian half m1 in [0, M/2] is computed; the Nyquist row and
// column (m = -M/2) hold the average of the samples at +M/2 and -M/2, which
// makes A_0 exactly Hermitian, so c2r equals the real part of the full
// complex inverse DFT.
//
// Implementation: the half plane (m1 in [0, M/2], m2 in [-M/2, M/2]) is cut
// into 16 x 16 tiles, rows of tiles spread over threads; a tile's samples
// touch a compact 3-D neighbourhood of the spectrum, which stays in cache.
// Per sample: kappa in double, wrapped (x into [-P_x/2, P_x/2), mirrored to
// kx >= 0, y and z into [0, P)), W tap weights per axis from the kernel's
// tap polynomials (no division, no modulo, no branch on the taps), then a W^3
// gather over the ghosted rows with 4-wide float vectors. Software pipeline:
// the taps of the next 16 samples are prepared and their rows prefetched
// while the current 16 are gathered; int16 and half are decoded inside the gather (half by bit moves,
// its 2^112 exponent fix folded into the x weights; int16's scale and offset
// applied once per sample, as the gather is linear).

#include "common/geometry.h"
#include "common/half_spectrum.h"
#include "server/interpolation_kernel.h"
#include "server/spectrum.h"

namespace fwvr {

struct SliceRequest {
  ViewBasis basis;
  int size = 0;        // M, even
  double pixel = 0;    // s, world units, > 0
  KernelSpec kernel;   // must be supported by the spectrum
  // Band limit: samples whose index lies outside the spectrum's fundamental
  // cell (|kappa_i| > P_i / 2 in any axis) are zero, i.e. the volume is taken
  // as its band-limited (sinc) interpolant. Without it the periodic DFT
  // repeats there and aliases into the image: pixels finer than the voxels
  // (s < s_i, e.g. along z of a 1:1:2 CT at s = 1) show a ghost copy, and the
  // corners of oblique slices pick up wrapped spectrum. false keeps the
  // periodic DFT everywhere (what the direct-DFT oracle tests compare with).
  bool band_limit = true;
};

// Throws fwvr::Error for an unsupported kernel, odd or non-positive size,
// or a non-positive / non-finite pixel size.
HalfSpectrum extract_slice(const Spectrum& spectrum, const SliceRequest& request, int threads = 0);

// The interpolated spectrum sum_n k(kappa - n) F[n] (separable, periodic,
// Hermitian) at one continuous index kappa = (kx, ky, kz), by the same code
// path as extract_slice (tests, direct paths). Throws like extract_slice for
// an unsupported kernel.
cfloat sample_spectrum(const Spectrum& spectrum, const KernelSpec& kernel, double kx, double ky,
                       double kz);

}  // namespace fwvr
