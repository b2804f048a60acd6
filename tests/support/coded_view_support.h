#pragma once
// A realistic view for the coded-stream tests: the analytic projection of the
// head phantom (exact, sharp edges, a large DC like a real X-ray image),
// taken to the Fourier domain and decomposed, plus its exact picture.

#include <array>

#include "client/fourier_wavelet_reconstruction.h"
#include "client/progressive_image.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "common/half_spectrum.h"
#include "common/image.h"
#include "common/image_synthesis.h"
#include "server/phantom.h"
#include "common/wavelet_filters.h"
#include "server/fourier_wavelet_decomposition.h"

namespace fwvr::testing {

struct CodedTestView {
  Image image;         // the projection (float)
  HalfSpectrum a0;     // r2c(image)
  WaveletBands bands;  // FWD of a0 to depth J
};

inline CodedTestView coded_test_view(int M, Wavelet wavelet, int J, Vec3 direction = {1, 0.3, 0.2}) {
  CodedTestView v;
  const int n = M;  // phantom voxel box of M^3, pixel 1
  v.image = project_phantom(head_phantom(), {n, n, n}, make_view_basis(direction), M, 1.0, 1, 2);
  v.a0 = HalfSpectrum(M);
  AlignedVector<float> in(v.image.pixels.begin(), v.image.pixels.end());
  FftPlan::r2c_3d(1, M, M, FftEffort::kEstimate).execute_r2c(in.data(), v.a0.data());
  v.bands = fourier_wavelet_decompose(v.a0, make_filter_bank(wavelet, M), J);
  return v;
}

// The picture of every band of `v`, unquantised, through the client's
// reconstruction (ProgressiveImage: nonpyramidal FWR + one c2r): the
// reference the coded stream is measured against.
inline Image exact_image(const CodedTestView& v, const FilterBank& bank, int J) {
  ProgressiveImage exact(bank, J);
  exact.add(J, BandKind::kApproximation, v.bands.approximation);
  for (int j = 1; j <= J; ++j)
    for (int k = 0; k < 3; ++k) exact.add(j, static_cast<BandKind>(k + 1), v.bands.details[j - 1][k]);
  return exact.image();
}

}  // namespace fwvr::testing
