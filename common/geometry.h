#pragma once
// The view geometry convention (docs/architecture.md, binding for server,
// client, tests and tools):
// * world units are the volume's physical units (mm), one voxel = 1 without
//   spacing; voxel (i, j, k) sits at ((i - Nx/2) sx, (j - Ny/2) sy, (k - Nz/2) sz),
//   integer division;
// * a view is a direction d (normalised here) and an up vector (default +z,
//   replaced by +y when |d . up| > 0.99); u = normalise(d x up) points right on
//   the screen, v = d x u points down, (u, v, d) is right-handed;
// * pixel (c, r) of an M x M image with pixel size s is the line integral along
//   d through (c - M/2) s u + (r - M/2) s v; values are density x world length.

#include <array>
#include <cmath>
#include <string>

namespace fwvr {

struct Vec3 {
  double x = 0, y = 0, z = 0;
  double operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
};

inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double norm(Vec3 a) { return std::sqrt(dot(a, a)); }

// Orthonormal camera frame of one view.
struct ViewBasis {
  Vec3 d;  // viewing direction (unit)
  Vec3 u;  // screen right (unit)
  Vec3 v;  // screen down (unit)
};

// Builds the frame under the convention above. Throws fwvr::Error for a zero
// or non-finite direction or up vector; a vector of any other magnitude
// (even 1e300 or 1e-300) gives the frame of the unit vector.
ViewBasis make_view_basis(Vec3 direction, Vec3 up = {0, 0, 1});

// A patient-frame view basis expressed in a volume's own frame: each vector
// w becomes D^T w, with D the volume's orthonormal direction matrix
// (server/volume.h: D[3 r + c] = component r of grid axis c). D^T = D^-1
// for an orthonormal D, so the projection of the volume seen along d with
// screen axes u, v in patient coordinates is the projection of the grid
// along D^T d with screen axes D^T u, D^T v; a D with determinant -1 (a
// mirrored grid, e.g. slices stored feet first) gives a left-handed basis in
// the volume frame, which the slice extractor takes as it is.
ViewBasis to_volume_frame(const ViewBasis& patient, const std::array<double, 9>& direction);

// Largest physical extent max_i N_i s_i and finest spacing min_i s_i of a
// volume (world units): the fit is s = extent / M (server/field_of_view.h).
double volume_extent(const std::array<int, 3>& dims, const std::array<double, 3>& spacing);
double finest_spacing(const std::array<double, 3>& spacing);
// The default image size of a view of a volume: M = its largest dimension
// N_i rounded up to a multiple of 2^max(J, 1) (so every band L_j = M / 2^j is
// even), the default of fwvr-render and of the server.
int default_image_size(const std::array<int, 3>& dims, int levels);

// Parses "x,y,z" (three finite numbers). Throws fwvr::Error naming `what`.
Vec3 parse_vec3(const std::string& text, const std::string& what);

}  // namespace fwvr
