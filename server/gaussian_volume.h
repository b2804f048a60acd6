#pragma once
// Band-limited test volumes with exact projections: sums of anisotropic 3-D
// Gaussians (tests and fwvr-tolerance-bench judge the tolerance rule on them,
// server/method_choice.h). A blob
//   g(x) = a exp(-1/2 (x - c)^T S^-1 (x - c))      (x, c in the volume frame,
//                                                  world units; S covariance)
// has the X-ray projection along d with screen axes u, v (common/geometry.h)
//   P g(p) = a sqrt(2 pi) sqrt(det S / det S2) exp(-1/2 q^T S2^-1 q),
//   S2 = B^T S B, B = [u v] (3 x 2), q = (p1 - u.c, p2 - v.c),
// the 2-D marginal of the 3-D Gaussian (same mass a (2 pi)^(3/2) sqrt(det S)).
// Sampled on the voxel grid (server/volume.h) it is band-limited to float
// precision when every standard deviation is >= 2.2 times the largest voxel
// spacing: the spectrum at the Nyquist frequency 1/(2 s) is
// exp(-2 pi^2 sd^2 / (4 s^2)) <= 4e-11 of its peak; random_gaussian_blobs
// also keeps every blob 6.5 standard deviations inside the grid
// (truncation < 1e-9), so the voxel volume's DTFT is the continuous
// transform and the exact projection above is the reference.

#include <array>
#include <cstdint>
#include <vector>

#include "common/geometry.h"
#include "common/image.h"
#include "server/volume.h"

namespace fwvr {

struct GaussianBlob {
  Vec3 centre;                       // volume frame, world units
  std::array<double, 9> covariance;  // S, row-major, symmetric positive definite, world units^2
  double amplitude = 1;              // a, density at the centre
};

// `count` blobs for a grid of `dims` and `spacing` (std::mt19937(seed)):
// random rotations, standard deviations uniform in [sd0, min(2 sd0,
// 0.9 h / 6.5)] with sd0 = 2.2 max_i s_i and h the grid's smallest half
// extent, centres where the blob stays 6.5 sd inside the grid, amplitudes in
// [0.5, 1.5]. Throws fwvr::Error when the grid is too small for such a blob.
std::vector<GaussianBlob> random_gaussian_blobs(const std::array<int, 3>& dims, const std::array<double, 3>& spacing,
                                                int count, uint32_t seed);
// The blobs sampled at the voxel positions ((i - N/2) s, ...).
Volume voxelise_gaussians(const std::vector<GaussianBlob>& blobs, const std::array<int, 3>& dims,
                          const std::array<double, 3>& spacing);
// The exact projection (above) on the M x M pixel grid of pixel size s,
// pixel (c, r) at ((c - M/2) s, (r - M/2) s) in (u, v), in double.
Image project_gaussians(const std::vector<GaussianBlob>& blobs, const ViewBasis& basis, int size, double pixel);

}  // namespace fwvr
