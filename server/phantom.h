#pragma once
// The 3-D head phantom of Kak & Slaney (docs/phantom.md): ten ellipsoids of
// constant density in the cube [-1, 1]^3, its voxelisation and its exact
// analytic projections.
//
// Ellipsoid: semi-axes a, b, c along x, y, z, rotated by phi about +z
// (counter-clockwise from +x: semi-axis a ends up along (cos phi, sin phi, 0)),
// then moved to (x0, y0, z0). Point p is inside when |S^-1 R(-phi) (p - p0)| <= 1,
// S = diag(a, b, c). Densities of overlapping ellipsoids add.
//
// Phantom <-> world (binding for voxelisation and projection alike): a volume
// of dims (Nx, Ny, Nz), spacing 1, puts voxel (i, j, k) at world position
// x = (i - Nx/2, j - Ny/2, k - Nz/2) (integer division, common/geometry.h);
// the phantom coordinate is p_i = x_i / h_i with h_i = N_i / 2.0 (real
// division), each axis by its own size. So the cube [-1, 1] spans exactly N_i
// world units (voxels) along each axis: for odd N it matches the voxel cells
// [-N/2.0, N/2.0] of the centred grid; for even N it is [-N/2, N/2] while the
// cells span [-N/2 - 1/2, N/2 - 1/2]: shifted by half a voxel, as the grid's
// centre (voxel N/2 at the origin) is. World lengths are voxels; projections
// are density x voxels.

#include <array>
#include <vector>

#include "common/geometry.h"
#include "common/image.h"
#include "server/volume.h"

namespace fwvr {

// One ellipsoid in phantom units (the cube [-1, 1]^3); phi in degrees.
struct Ellipsoid {
  double a, b, c;        // semi-axes along x, y, z before rotation
  double x0, y0, z0;     // centre
  double phi_deg;        // rotation about +z, counter-clockwise from +x
  double density;        // added to every point inside
};

// Density sets of docs/phantom.md: the high-contrast set (Yu, Ye & Wang 2004,
// the default, values in [0, 1]) or the original Kak-Slaney set (2.0, -0.98,
// +-0.02, 0.01: the brain is 1.02 and its features differ by 1-2 %).
enum class PhantomDensities { kHighContrast, kKakSlaney };

// The ten ellipsoids a..j of docs/phantom.md, in table order.
std::vector<Ellipsoid> head_phantom(PhantomDensities densities = PhantomDensities::kHighContrast);

// Sum of the densities of the ellipsoids containing the phantom-coordinate
// point (px, py, pz) (boundary points count as inside). The membership test
// is the same arithmetic voxelise_phantom uses, so both agree bit for bit.
double phantom_density(const std::vector<Ellipsoid>& ellipsoids, double px, double py, double pz);

// Discrete cubic (fourth-order) B-spline weights of the voxeliser, per axis:
// B3(t) at the fine offsets t = -1.5, -1, ..., 1.5 voxels, normalised to sum
// to one: (1, 8, 23, 32, 23, 8, 1) / 96. The weights of each parity (even and
// odd offsets) sum to 1/2, so the fine grid is a partition of unity.
constexpr std::array<double, 7> kPhantomSmoothingWeights = {
    1.0 / 96, 8.0 / 96, 23.0 / 96, 32.0 / 96, 23.0 / 96, 8.0 / 96, 1.0 / 96};

// Voxelises the ellipsoids on a dims grid (spacing 1) as the paper does:
// supersampled x2 and weighted with the cubic B-spline at the coarse scale,
//   V(i, j, k) = sum_{a,b,c in -3..3} w_a w_b w_c f(x_i + a/2, y_j + b/2, z_k + c/2),
// with f the exact point membership (phantom_density) at every fine point and
// w = kPhantomSmoothingWeights. Equivalently V(x) = f_s(x), the smoothed field
// of project_smoothed_phantom, sampled at the voxel centres. sum(V) =
// (1/8) sum_fine f (the midpoint rule of the phantom's mass) as long as the
// phantom lies within world [1 - N/2, N/2 - 2] on each axis (where every fine
// sample gets its full weight 1/8 from the voxels); the head reaches 0.92 N/2
// along y and 0.9 N/2 along z, so that holds for N >= 50. On smaller grids V
// is still f_s at every voxel, but f_s reaches past the faces and sum(V)
// falls short of the mass.
// Computed fine plane by fine plane along z, separably (x, then y, then z),
// multi-threaded over slabs of z (`threads` as parallel_for; 0 = default);
// per thread one fine row and one x-filtered fine plane (Nx x (2 Ny + 5)
// doubles), never the fine grid. Membership is tested only near the ends of
// each ellipsoid's analytic x-interval on a fine row (the samples well inside
// are inside). Throws fwvr::Error for a dimension < 1 or > 4096, more than
// 2^32 voxels, or an ellipsoid with a semi-axis <= 0.
Volume voxelise_phantom(const std::vector<Ellipsoid>& ellipsoids, std::array<int, 3> dims,
                        int threads = 0);
Volume voxelise_phantom(std::array<int, 3> dims,
                        PhantomDensities densities = PhantomDensities::kHighContrast,
                        int threads = 0);

// Exact X-ray image of the (unsmoothed) ellipsoids under the geometry
// convention: pixel (c, r) of the size x size image with pixel size `pixel`
// (world units) is sum_e rho_e * |chord_e| along the line through
// q = (c - size/2) pixel u + (r - size/2) pixel v (integer division) with
// direction d. Per ellipsoid the line maps to alpha + t beta in unit-sphere
// coordinates (alpha = S^-1 R(-phi)(q / h - p0), beta = S^-1 R(-phi)(d / h));
// |alpha + t beta| = 1 gives chord = 2 sqrt((alpha.beta)^2 - |beta|^2 (|alpha|^2 - 1)) / |beta|^2
// world units (|d| = 1). With supersample = k > 1 each pixel is the mean of k x k
// rays at sub-pixel offsets ((i + 1/2)/k - 1/2) pixel along u and v (a box
// pixel instead of a point sample). Multi-threaded over rows. Throws
// fwvr::Error for size < 1, pixel <= 0 or non-finite, supersample < 1, a
// dimension < 1, or an ellipsoid with a semi-axis <= 0.
Image project_phantom(const std::vector<Ellipsoid>& ellipsoids, std::array<int, 3> dims,
                      const ViewBasis& basis, int size, double pixel, int supersample = 1,
                      int threads = 0);

// Exact X-ray image of the smoothed field the voxeliser samples,
//   f_s(x) = sum_t w(t) f(x + t),  t = (a, b, c)/2 voxels, a, b, c in -3..3,
//   w(t) = w_a w_b w_c (kPhantomSmoothingWeights),
// so V(i, j, k) = f_s(x_ijk) exactly. A shift along d does not change a line
// integral, so P f_s(q) = sum_t w(t) P f(q + t) = sum_t w(t) P f(q + (t.u) u + (t.v) v):
// 343 analytic projections per pixel, fewer after merging the offsets whose
// image-plane shifts coincide (49 for an axis-aligned d). This is the natural
// exact reference for renderings of the voxelised phantom: what remains
// between it and a renderer is the renderer's own discretisation along the
// ray and in frequency. Same geometry, threads and errors as project_phantom.
Image project_smoothed_phantom(const std::vector<Ellipsoid>& ellipsoids,
                               std::array<int, 3> dims, const ViewBasis& basis, int size,
                               double pixel, int threads = 0);

}  // namespace fwvr
