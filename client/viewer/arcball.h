#pragma once
// Arcball rotation of the view (Shoemake, "ARCBALL: a user interface for
// specifying three-dimensional orientation using a mouse", Graphics Interface
// 1992), in the geometry convention of common/geometry.h.
//
// Screen points are mapped to the unit sphere in camera coordinates
// (a, b, c): a along u (right), b along -v (up on the screen), c along -d
// (towards the viewer). Inside the disc of radius 1 the point is lifted onto
// the sphere, outside it is projected onto the rim (c = 0). Dragging from p0
// to p1 turns the *object* by the shortest-arc rotation taking p0 to p1, so
// the surface point under the mouse follows the mouse. The X-ray projection is
// orthographic and the object stays put in world space, so the camera frame
// is turned by the inverse rotation instead: d' = q^-1 d, up' = q^-1 up.

#include "common/geometry.h"

namespace fwvr {

// Unit quaternion w + x i + y j + z k; rotate(q, p) = q p q^-1.
struct Quaternion {
  double w = 1, x = 0, y = 0, z = 0;
};

Quaternion operator*(const Quaternion& a, const Quaternion& b);  // Hamilton product: b first, then a
Quaternion conjugate(const Quaternion& q);                        // the inverse of a unit quaternion
Quaternion normalise(const Quaternion& q);                        // identity for a zero quaternion
Quaternion axis_angle(Vec3 axis, double radians);                 // axis need not be unit; zero -> identity
Vec3 rotate(const Quaternion& q, Vec3 p);

// Shortest-arc rotation taking unit vector `from` to unit vector `to`, with the
// exact angle acos(from . to) (not Shoemake's doubled angle). For opposite
// vectors the axis is any vector perpendicular to `from`.
Quaternion rotation_between(Vec3 from, Vec3 to);

// Camera frame of the viewer: direction d and an up vector kept exactly
// perpendicular to d (up = -v), so make_view_basis never swaps it for +y.
struct ViewOrientation {
  Vec3 direction{0, 1, 0};  // patient frame (LPS): from the front, superior up
  Vec3 up{0, 0, 1};
};

// Normalises d and replaces up by -v of make_view_basis(d, up): the result is
// orthonormal and describes the same screen. Throws fwvr::Error for a zero or
// non-finite input (common/geometry.h).
ViewOrientation orthonormalise(const ViewOrientation& o);

// Point on the arcball of a screen position given in pixels (x right, y down,
// any origin) around the ball's centre (cx, cy) with radius `radius` pixels.
// Returned in camera coordinates (a, b, c) as described above.
Vec3 arcball_point(double x, double y, double cx, double cy, double radius);

// One drag: remembers the frame and the sphere point at the press, and gives
// the frame for every later mouse position (absolute, not incremental, so
// returning the mouse to the press point restores the view exactly).
class ArcballDrag {
 public:
  ArcballDrag(const ViewOrientation& start, double x, double y, double cx, double cy, double radius);
  ViewOrientation at(double x, double y) const;

 private:
  ViewBasis basis_;  // of the start frame
  Vec3 start_point_;  // world coordinates
  double cx_, cy_, radius_;
};

}  // namespace fwvr
