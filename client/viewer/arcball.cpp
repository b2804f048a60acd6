#include "client/viewer/arcball.h"

#include <cmath>

namespace fwvr {
namespace {

Vec3 imaginary(const Quaternion& q) { return {q.x, q.y, q.z}; }

// Camera (a, b, c) -> world: a u + b (-v) + c (-d).
Vec3 to_world(const ViewBasis& b, Vec3 p) { return p.x * b.u - p.y * b.v - p.z * b.d; }

}  // namespace

Quaternion operator*(const Quaternion& a, const Quaternion& b) {
  return {a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
          a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
          a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
          a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w};
}

Quaternion conjugate(const Quaternion& q) { return {q.w, -q.x, -q.y, -q.z}; }

Quaternion normalise(const Quaternion& q) {
  const double n = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  if (!(n > 0) || !std::isfinite(n)) return {};
  return {q.w / n, q.x / n, q.y / n, q.z / n};
}

Quaternion axis_angle(Vec3 axis, double radians) {
  const double n = norm(axis);
  if (!(n > 0)) return {};
  const double s = std::sin(radians / 2) / n;
  return {std::cos(radians / 2), s * axis.x, s * axis.y, s * axis.z};
}

Vec3 rotate(const Quaternion& q, Vec3 p) {
  // p' = p + 2 w (r x p) + 2 r x (r x p), r the imaginary part (q unit).
  const Vec3 r = imaginary(q);
  const Vec3 t = 2.0 * cross(r, p);
  return p + q.w * t + cross(r, t);
}

Quaternion rotation_between(Vec3 from, Vec3 to) {
  // q = normalise(1 + from.to, from x to) has half the angle of (from.to,
  // from x to) and so rotates by exactly acos(from.to).
  const double c = dot(from, to);
  if (c < -1 + 1e-12) {
    Vec3 axis = cross(from, {1, 0, 0});
    if (norm(axis) < 1e-6) axis = cross(from, {0, 1, 0});
    return axis_angle(axis, M_PI);
  }
  const Vec3 a = cross(from, to);
  return normalise({1 + c, a.x, a.y, a.z});
}

ViewOrientation orthonormalise(const ViewOrientation& o) {
  const ViewBasis b = make_view_basis(o.direction, o.up);
  return {b.d, -1.0 * b.v};
}

Vec3 arcball_point(double x, double y, double cx, double cy, double radius) {
  const double a = (x - cx) / radius;
  const double b = (cy - y) / radius;
  const double r2 = a * a + b * b;
  if (r2 <= 1) return {a, b, std::sqrt(1 - r2)};
  const double r = std::sqrt(r2);
  return {a / r, b / r, 0};
}

ArcballDrag::ArcballDrag(const ViewOrientation& start, double x, double y, double cx, double cy,
                         double radius)
    : basis_(make_view_basis(start.direction, start.up)), cx_(cx), cy_(cy), radius_(radius) {
  start_point_ = to_world(basis_, arcball_point(x, y, cx_, cy_, radius_));
}

ViewOrientation ArcballDrag::at(double x, double y) const {
  const Vec3 p = to_world(basis_, arcball_point(x, y, cx_, cy_, radius_));
  const Quaternion inverse = conjugate(rotation_between(start_point_, p));
  return orthonormalise({rotate(inverse, basis_.d), rotate(inverse, -1.0 * basis_.v)});
}

}  // namespace fwvr
