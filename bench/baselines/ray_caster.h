#pragma once
// Spatial-domain ray casting: the accuracy and speed reference of the study
// (issue "measured study"). Same geometry as FVR (common/geometry.h):
// pixel (c, r) of a size x size image with pixel size s is the line integral
//   P(c, r) = integral f(q + t d) dt,   q = (c - size/2) s u + (r - size/2) s v
// (integer division), in density x world length, where f is the continuous
// field reconstructed from the voxels: voxel (i, j, k) sits at world
// ((i - Nx/2) sx, (j - Ny/2) sy, (k - Nz/2) sz), so a world point x has the
// continuous index g_a = x_a / s_a + N_a/2 (a = x, y, z) and
//   trilinear: f(x) = sum of the 8 voxels around g with the tent weights,
//              voxels outside the grid are 0 (so f is continuous, non-zero on
//              the open index box (-1, N_a) and exactly 0 on its faces);
//   nearest:   f(x) = V(round(g)), non-zero on the index box [-1/2, N_a - 1/2).
//
// Quadrature: the composite midpoint rule on one lattice per view,
//   P ~= h sum_k f(q + t_k d),  t_k = (k + 1/2) h,  h = step x min(sx, sy, sz)
// (world units; t = 0 is the image plane through the origin). The ray is
// clipped to the support box above by the slab method, so only the k whose
// t_k lie inside are visited: the sum is the midpoint rule over the whole
// line, no empty step is taken, and the lattice does not depend on where a
// ray enters (neighbouring rays are sampled consistently).
// Why midpoint and not trapezoid: on a smooth piece both are second order,
// the midpoint's error constant is half the trapezoid's (h^2/24 f'' against
// h^2/12 f'' per unit length), both integrate a linear piece exactly, and
// the midpoint never samples the clip boundary, where rounding could put a
// sample on the wrong side. Along an axis through voxel centres with a step
// that divides the voxel the lattice is aligned with the voxel grid, f is
// piecewise linear between the nodes and the rule returns the plain voxel sum
// x spacing (to float rounding): the exactness oracle of docs/method.md.
// Along an oblique ray the trilinear f is a cubic in t inside each cell with
// kinks at cell faces, so the error is O(h^2) (measured by the tests).
//
// Implementation: per view, the continuous-index origin of pixel (0, 0) and
// its increments per column, row and sample (de = h d_a / s_a) are
// precomputed; per ray, the slab method (multiplications by precomputed
// reciprocals of d_a / s_a) gives the support segment and the interior
// segment (index box [0, N_a - 1] where all 8 corners exist); per sample the position is g_first + j de (one multiply-add
// per axis, no division, no accumulated rounding), the corners are addressed
// by precomputed strides, and only samples between the two segments (at most
// a few per ray end) take the bounds-checked path. Positions are in double
// (a float index loses 3e-5 voxel at N = 512), weights and lerps in float, the
// ray sum in double. Rays are processed in 8 x 8 pixel tiles whose 64 rays,
// sharing the lattice t_k, are marched together 32 samples at a time: the
// voxels of the tile's beam at the current depth stay in cache for all of
// them. Rows of tiles are dealt round-robin to the threads of
// common/parallel.h, which balances the load when the object is not centred.
// Results do not depend on the thread count (bit for bit).

#include "common/geometry.h"
#include "common/image.h"
#include "server/volume.h"

namespace fwvr {

enum class RaySampling { kTrilinear, kNearest };

struct RayCastOptions {
  // Sample spacing along the ray in voxels of the smallest spacing:
  // h = step x min(sx, sy, sz) world units. In [1e-4, 0.5]: 0.5 is the
  // largest step of the study's definition ("step <= 0.5 voxel"), 1e-4 (1e4
  // samples per voxel of ray length) is far below any useful step.
  double step = 0.5;
  int threads = 0;                                 // 0: default_thread_count()
  RaySampling sampling = RaySampling::kTrilinear;  // reconstruction of f between voxels
};

// Renders the size x size X-ray image of `volume` seen along basis.d (see
// above). `basis` must be orthonormal (make_view_basis). Throws fwvr::Error
// for size < 1 or > 16384, a non-positive or non-finite pixel, an empty
// volume (a dimension < 1 or data.size() != voxel_count()), a non-positive or
// non-finite spacing, a step outside [1e-4, 0.5] or a basis that is not
// orthonormal to 1e-6.
Image ray_cast(const Volume& volume, const ViewBasis& basis, int size, double pixel,
               const RayCastOptions& options = {});

}  // namespace fwvr
