// Arcball: quaternion algebra against direct vector formulas, the drag's
// screen conventions, and orthonormality of the frame after many drags.

#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "client/viewer/arcball.h"
#include "common/error.h"

using namespace fwvr;

namespace {

// Doubles: the rotations below are a few products of unit quaternions, so
// errors stay at a few ulps; 1e-12 leaves room without hiding a wrong sign.
constexpr double kTol = 1e-12;

bool near(Vec3 a, Vec3 b, double tol = kTol) { return norm(a - b) <= tol; }

Vec3 random_unit(std::mt19937& rng) {
  std::normal_distribution<double> n;
  Vec3 v{n(rng), n(rng), n(rng)};
  return (1.0 / norm(v)) * v;
}

}  // namespace

TEST_CASE("rotation_between takes one unit vector to the other by the exact angle", "[viewer]") {
  std::mt19937 rng(7);
  for (int i = 0; i < 200; ++i) {
    const Vec3 a = random_unit(rng), b = random_unit(rng);
    const Quaternion q = rotation_between(a, b);
    CHECK(std::abs(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z - 1) < kTol);
    CHECK(near(rotate(q, a), b, 1e-10));
    // The angle of q is acos(a.b): cos(angle / 2) = q.w.
    CHECK(std::abs(2 * std::acos(std::clamp(q.w, -1.0, 1.0)) - std::acos(dot(a, b))) < 1e-6);
  }
  // Opposite vectors: any half turn about a perpendicular axis.
  const Vec3 x{1, 0, 0};
  CHECK(near(rotate(rotation_between(x, -1.0 * x), x), -1.0 * x, 1e-12));
}

TEST_CASE("quaternion product composes rotations right to left", "[viewer]") {
  std::mt19937 rng(11);
  for (int i = 0; i < 100; ++i) {
    const Quaternion a = axis_angle(random_unit(rng), 0.3 + i * 0.05);
    const Quaternion b = axis_angle(random_unit(rng), 1.1 - i * 0.02);
    const Vec3 p = random_unit(rng);
    CHECK(near(rotate(a * b, p), rotate(a, rotate(b, p))));
    CHECK(near(rotate(conjugate(a), rotate(a, p)), p));
  }
  // A quarter turn about +z takes +x to +y (right-handed).
  CHECK(near(rotate(axis_angle({0, 0, 1}, M_PI / 2), {1, 0, 0}), {0, 1, 0}));
  // Degenerate input: zero axis and zero quaternion give the identity.
  CHECK(near(rotate(axis_angle({0, 0, 0}, 1.0), {1, 2, 3}), {1, 2, 3}));
  CHECK(near(rotate(normalise(Quaternion{0, 0, 0, 0}), {1, 2, 3}), {1, 2, 3}));
}

TEST_CASE("arcball_point lifts the disc onto the front hemisphere", "[viewer]") {
  CHECK(near(arcball_point(100, 100, 100, 100, 50), {0, 0, 1}));
  // Screen y grows downwards, the ball's b axis upwards.
  CHECK(near(arcball_point(100, 75, 100, 100, 50), {0, 0.5, std::sqrt(0.75)}));
  CHECK(near(arcball_point(130, 100, 100, 100, 50), {0.6, 0, 0.8}));
  // Outside the disc: on the rim.
  CHECK(near(arcball_point(300, 100, 100, 100, 50), {1, 0, 0}));
}

TEST_CASE("dragging right turns the camera towards screen right", "[viewer]") {
  // d = +x, up = +z: u = d x up = -y, v = d x u = -z.
  const ViewOrientation start{{1, 0, 0}, {0, 0, 1}};
  const ArcballDrag drag(start, 200, 200, 200, 200, 100);
  // Back at the press point: the start frame.
  const ViewOrientation same = drag.at(200, 200);
  CHECK(near(same.direction, start.direction));
  CHECK(near(same.up, start.up));
  // 30 px right on a 100 px ball: the surface point under the mouse moves
  // from the front (-d) by asin(0.3) towards u. The object turns that way, so
  // the camera turns the other way: d moves towards u = -y, up stays +z.
  const ViewOrientation right = drag.at(230, 200);
  const double angle = std::asin(0.3);
  CHECK(near(right.direction, {std::cos(angle), -std::sin(angle), 0}, 1e-10));
  CHECK(near(right.up, {0, 0, 1}, 1e-10));
  // Dragging up: the front turns up (+z), so the camera sinks below the
  // object and looks up at it: d gains +z, up tilts towards -d.
  const ViewOrientation up = drag.at(200, 170);
  CHECK(near(up.direction, {std::cos(angle), 0, std::sin(angle)}, 1e-10));
  CHECK(near(up.up, {-std::sin(angle), 0, std::cos(angle)}, 1e-10));
}

TEST_CASE("direction and up stay orthonormal over many drags", "[viewer]") {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> pos(0, 400);
  ViewOrientation o{{0.3, -0.2, 0.9}, {0, 0, 1}};
  o = orthonormalise(o);
  for (int i = 0; i < 2000; ++i) {
    const ArcballDrag drag(o, pos(rng), pos(rng), 200, 200, 150);
    o = drag.at(pos(rng), pos(rng));
  }
  CHECK(std::abs(norm(o.direction) - 1) < 1e-12);
  CHECK(std::abs(norm(o.up) - 1) < 1e-12);
  CHECK(std::abs(dot(o.direction, o.up)) < 1e-12);
  // The frame the server builds from it keeps up as -v (no +y substitution).
  const ViewBasis b = make_view_basis(o.direction, o.up);
  CHECK(near(-1.0 * b.v, o.up, 1e-12));
}

TEST_CASE("orthonormalise rejects an unusable frame", "[viewer]") {
  CHECK_THROWS_AS(orthonormalise({{0, 0, 0}, {0, 0, 1}}), Error);
  CHECK_THROWS_AS(orthonormalise({{NAN, 0, 0}, {0, 0, 1}}), Error);
  // up parallel to d: the geometry convention's +y replacement, then -v.
  const ViewOrientation o = orthonormalise({{0, 0, 2}, {0, 0, 1}});
  CHECK(near(o.direction, {0, 0, 1}));
  CHECK(std::abs(dot(o.direction, o.up)) < kTol);
}
