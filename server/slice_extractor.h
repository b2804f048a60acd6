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
};

// Throws fwvr::Error for an unsupported kernel, odd or non-positive size,
// or a non-positive / non-finite pixel size.
HalfSpectrum extract_slice(const Spectrum& spectrum, const SliceRequest& request, int threads = 0);

}  // namespace fwvr
