// make_view_basis against the unit-vector frame for vectors of every finite
// magnitude (issue #11: 1e155 and up overflowed the norm to a NaN basis).

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "common/error.h"
#include "common/geometry.h"

using namespace fwvr;

namespace {

double distance(Vec3 a, Vec3 b) { return norm(a - b); }

bool finite_unit(Vec3 a) {
  return std::isfinite(a.x) && std::isfinite(a.y) && std::isfinite(a.z) && std::abs(norm(a) - 1) < 1e-15;
}

}  // namespace

TEST_CASE("the view basis does not depend on the magnitude of direction or up", "[geometry]") {
  const Vec3 d{0.3, -0.8, 0.5}, up{0.1, 0.2, 1};
  const ViewBasis ref = make_view_basis(d, up);
  // 1e155: |d|^2 overflows; 1e-160: |d|^2 underflows (denormal inputs carry
  // their own rounding, so only an axis vector is checked at that scale).
  for (double scale : {1e300, 1e155, std::numeric_limits<double>::max() / 2, 1e-160, 1e-300}) {
    for (double up_scale : {1.0, 1e300, 1e-300}) {
      INFO("scale " << scale << " up scale " << up_scale);
      const ViewBasis b = make_view_basis(scale * d, up_scale * up);
      CHECK(finite_unit(b.d));
      CHECK(finite_unit(b.u));
      CHECK(finite_unit(b.v));
      // The scaled components are exact to a few ulps of the ratios.
      CHECK(distance(b.d, ref.d) < 1e-13);
      CHECK(distance(b.u, ref.u) < 1e-13);
      CHECK(distance(b.v, ref.v) < 1e-13);
    }
  }
  const ViewBasis axis = make_view_basis({1e300, 0, 0});
  CHECK(distance(axis.d, {1, 0, 0}) == 0);
  CHECK(finite_unit(axis.u));
  const ViewBasis tiny = make_view_basis({0, 0, std::numeric_limits<double>::denorm_min()}, {0, 1e-310, 0});
  CHECK(distance(tiny.d, {0, 0, 1}) == 0);
}

TEST_CASE("zero and non-finite vectors are refused", "[geometry]") {
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(make_view_basis({0, 0, 0}), Error);
  CHECK_THROWS_AS(make_view_basis({inf, 0, 0}), Error);
  CHECK_THROWS_AS(make_view_basis({nan, 1, 0}), Error);
  CHECK_THROWS_AS(make_view_basis({1, 0, 0}, {0, 0, 0}), Error);
  CHECK_THROWS_AS(make_view_basis({1, 0, 0}, {0, inf, 0}), Error);
}
