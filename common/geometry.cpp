#include "common/geometry.h"

#include <algorithm>
#include <cstdlib>
#include <sstream>

#include "common/error.h"

namespace fwvr {
namespace {

bool finite(Vec3 a) { return std::isfinite(a.x) && std::isfinite(a.y) && std::isfinite(a.z); }

// a / |a| for a finite a, {0, 0, 0} for a zero one. Divided by its largest
// |component| m first, so every component is in [-1, 1] with one at +-1 and
// the norm is in [1, sqrt 3]: dot(a, a) itself overflows to inf for
// |a| >~ 1.3e154 and underflows to 0 for |a| <~ 1.5e-154.
Vec3 unit(Vec3 a) {
  const double m = std::max({std::abs(a.x), std::abs(a.y), std::abs(a.z)});
  if (m == 0) return {};
  const Vec3 s{a.x / m, a.y / m, a.z / m};  // not (1 / m) a: 1 / m overflows for denormal m
  return (1.0 / norm(s)) * s;
}

}  // namespace

ViewBasis make_view_basis(Vec3 direction, Vec3 up) {
  require(finite(direction), "view direction must be finite");
  require(finite(up), "up vector must be finite");
  ViewBasis b;
  b.d = unit(direction);
  require(norm(b.d) > 0.5, "view direction must not be zero");
  Vec3 w = unit(up);
  require(norm(w) > 0.5, "up vector must not be zero");
  if (std::abs(dot(b.d, w)) > 0.99) w = {0, 1, 0};
  const Vec3 u = cross(b.d, w);
  b.u = (1.0 / norm(u)) * u;
  b.v = cross(b.d, b.u);
  return b;
}

ViewBasis to_volume_frame(const ViewBasis& patient, const std::array<double, 9>& m) {
  const auto t = [&m](Vec3 w) {
    return Vec3{m[0] * w.x + m[3] * w.y + m[6] * w.z, m[1] * w.x + m[4] * w.y + m[7] * w.z,
                m[2] * w.x + m[5] * w.y + m[8] * w.z};
  };
  return {t(patient.d), t(patient.u), t(patient.v)};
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

double volume_extent(const std::array<int, 3>& dims, const std::array<double, 3>& spacing) {
  double e = 0;
  for (int i = 0; i < 3; ++i) e = std::max(e, dims[i] * spacing[i]);
  return e;
}

double finest_spacing(const std::array<double, 3>& spacing) {
  return std::min({spacing[0], spacing[1], spacing[2]});
}

int default_image_size(const std::array<int, 3>& dims, int levels) {
  const int n = std::max({dims[0], dims[1], dims[2]});
  const int step = 1 << std::max(levels, 1);
  return (n + step - 1) / step * step;
}

}  // namespace fwvr
