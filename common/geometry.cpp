#include "common/geometry.h"

#include <cstdlib>
#include <sstream>

#include "common/error.h"

namespace fwvr {
namespace {

bool finite(Vec3 a) { return std::isfinite(a.x) && std::isfinite(a.y) && std::isfinite(a.z); }

}  // namespace

ViewBasis make_view_basis(Vec3 direction, Vec3 up) {
  require(finite(direction), "view direction must be finite");
  require(finite(up), "up vector must be finite");
  const double dn = norm(direction);
  require(dn > 1e-12, "view direction must not be zero");
  require(norm(up) > 1e-12, "up vector must not be zero");
  ViewBasis b;
  b.d = (1.0 / dn) * direction;
  Vec3 w = (1.0 / norm(up)) * up;
  if (std::abs(dot(b.d, w)) > 0.99) w = {0, 1, 0};
  const Vec3 u = cross(b.d, w);
  b.u = (1.0 / norm(u)) * u;
  b.v = cross(b.d, b.u);
  return b;
}

Vec3 parse_vec3(const std::string& text, const std::string& what) {
  double c[3];
  const char* p = text.c_str();
  for (int i = 0; i < 3; ++i) {
    char* end = nullptr;
    c[i] = std::strtod(p, &end);
    require(end != p && std::isfinite(c[i]),
            what + ": expected three finite numbers x,y,z, got '" + text + "'");
    p = end;
    if (i < 2) {
      require(*p == ',', what + ": expected three comma-separated numbers, got '" + text + "'");
      ++p;
    }
  }
  require(*p == '\0', what + ": trailing characters in '" + text + "'");
  return {c[0], c[1], c[2]};
}

}  // namespace fwvr
