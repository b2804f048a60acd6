#include "server/interpolation_kernel.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <mutex>
#include <utility>
#include <numbers>

#include "common/error.h"

namespace fwvr {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr int kMinWindowWidth = 4;  // Kaiser-Bessel / ES widths 4..8
constexpr int kMaxWindowWidth = 8;

// 16-point Gauss-Legendre nodes and weights on [-1, 1] (Newton on P_16).
struct GaussLegendre16 {
  std::array<double, 16> x{}, w{};
  GaussLegendre16() {
    constexpr int n = 16;
    for (int i = 0; i < n; ++i) {
      double z = std::cos(kPi * (i + 0.75) / (n + 0.5)), dp = 0;
      for (int it = 0; it < 100; ++it) {
        double p0 = 1, p1 = z;
        for (int k = 2; k <= n; ++k) {
          const double p2 = ((2 * k - 1) * z * p1 - (k - 1) * p0) / k;
          p0 = p1;
          p1 = p2;
        }
        dp = n * (z * p1 - p0) / (z * z - 1);
        const double dz = p1 / dp;
        z -= dz;
        if (std::abs(dz) < 1e-16) break;
      }
      x[i] = z;
      w[i] = 2 / ((1 - z * z) * dp * dp);
    }
  }
};

const GaussLegendre16& gauss16() {
  static const GaussLegendre16 g;
  return g;
}

// Composite 16-point Gauss-Legendre of f over [a, b] with `pieces` pieces.
template <class F>
double integrate(F&& f, double a, double b, int pieces) {
  const auto& g = gauss16();
  const double h = (b - a) / pieces;
  double sum = 0;
  for (int p = 0; p < pieces; ++p) {
    const double mid = a + (p + 0.5) * h;
    for (int i = 0; i < 16; ++i) sum += g.w[i] * f(mid + 0.5 * h * g.x[i]);
  }
  return 0.5 * h * sum;
}

double sinc(double t) {
  if (std::abs(t) < 1e-8) return 1.0 - (kPi * t) * (kPi * t) / 6.0;
  return std::sin(kPi * t) / (kPi * t);
}

double sigma_of(const KernelSpec& k) { return k.oversampling > 0 ? k.oversampling : 2.0; }

double kb_beta(const KernelSpec& k) {
  const double s = sigma_of(k), a = k.width / s * (s - 0.5);
  return kPi * std::sqrt(std::max(a * a - 0.8, 0.25));  // > 0 for every W >= 4, sigma >= 1
}
double es_beta(const KernelSpec& k) { return 0.97 * kPi * (1 - 0.5 / sigma_of(k)) * k.width; }

// sinh(x)/x for x = sqrt(y), continued to y < 0 as sin(sqrt(-y))/sqrt(-y).
double sinhc_sqrt(double y) {
  if (std::abs(y) < 1e-10) return 1.0 + y / 6.0;
  if (y > 0) {
    const double s = std::sqrt(y);
    return std::sinh(s) / s;
  }
  const double s = std::sqrt(-y);
  return std::sin(s) / s;
}

// Unnormalised ES transfer, pedestal e^-beta removed:
// (W/2) int (exp(beta (cos th - 1)) - e^-beta) cos(pi W t sin th) cos th dth
// over [-pi/2, pi/2], after q = (W/2) sin(th): the integrand is analytic.
double es_transfer_raw(int width, double beta, double t) {
  const double edge = std::exp(-beta);
  const double omega = kPi * width * t;
  const int pieces = 2 * width + 4 * static_cast<int>(std::ceil(std::abs(omega) / kPi));
  auto f = [&](double th) {
    return (std::exp(beta * (std::cos(th) - 1)) - edge) * std::cos(omega * std::sin(th)) * std::cos(th);
  };
  return width * integrate(f, 0.0, kPi / 2, pieces);  // (W/2) * 2 (even integrand)
}

// ES integral (khat(0) before normalisation); memoised per (W, beta) since
// every kernel_value / kernel_transfer call divides by it.
double es_norm(int width, double beta) {
  static std::mutex mutex;
  static std::map<std::pair<int, double>, double> cache;
  std::lock_guard<std::mutex> lock(mutex);
  auto [it, fresh] = cache.try_emplace({width, beta}, 0.0);
  if (fresh) it->second = es_transfer_raw(width, beta, 0.0);
  return it->second;
}

double keys(double q) {
  constexpr double a = -0.5;
  q = std::abs(q);
  if (q < 1) return ((a + 2) * q - (a + 3)) * q * q + 1;
  if (q < 2) return ((a * q - 5 * a) * q + 8 * a) * q - 4 * a;
  return 0;
}

double bspline3(double q) {
  q = std::abs(q);
  if (q < 1) return 2.0 / 3.0 - q * q + 0.5 * q * q * q;
  if (q < 2) {
    const double r = 2 - q;
    return r * r * r / 6.0;
  }
  return 0;
}

bool is_window(KernelType t) { return t == KernelType::kKaiserBessel || t == KernelType::kExpSemicircle; }

std::string join_names() {
  std::string s;
  for (const auto& n : kernel_names()) s += (s.empty() ? "" : ", ") + n;
  return s;
}

}  // namespace

void check_kernel(const KernelSpec& k) {
  switch (k.type) {
    case KernelType::kNearest: require(k.width == 1, "nearest kernel must have width 1"); return;
    case KernelType::kTrilinear: require(k.width == 2, "linear kernel must have width 2"); return;
    case KernelType::kTricubic: require(k.width == 4, "cubic kernel must have width 4"); return;
    case KernelType::kBspline: require(k.width == 4, "bspline kernel must have width 4"); return;
    case KernelType::kKaiserBessel:
    case KernelType::kExpSemicircle:
      require(k.width >= kMinWindowWidth && k.width <= kMaxWindowWidth,
              "Kaiser-Bessel / ES kernel width must be 4..8, got " + std::to_string(k.width));
      return;
  }
  throw Error("unknown interpolation kernel type");
}

KernelSpec parse_kernel(const std::string& name) {
  std::string base = name;
  int pre = -1;  // -1: the kernel's default
  if (base.size() > 4 && base.compare(base.size() - 4, 4, "+pre") == 0) {
    pre = 1;
    base.resize(base.size() - 4);
  } else if (base.size() > 4 && base.compare(base.size() - 4, 4, "-pre") == 0) {
    pre = 0;
    base.resize(base.size() - 4);
  }
  KernelSpec k;
  if (base == "nearest") k = {KernelType::kNearest, 1, false};
  else if (base == "linear" || base == "trilinear") k = {KernelType::kTrilinear, 2, false};
  else if (base == "cubic" || base == "tricubic") k = {KernelType::kTricubic, 4, false};
  else if (base == "bspline") k = {KernelType::kBspline, 4, false};
  else if (base.size() == 3 && (base.rfind("kb", 0) == 0 || base.rfind("es", 0) == 0) &&
           base[2] >= '0' + kMinWindowWidth && base[2] <= '0' + kMaxWindowWidth)
    k = {base[0] == 'k' ? KernelType::kKaiserBessel : KernelType::kExpSemicircle, base[2] - '0', true};
  else
    throw Error("unknown interpolation kernel '" + name + "'; valid: " + join_names() +
                " (optionally with +pre or -pre)");
  if (pre >= 0) k.premultiply = pre == 1;
  return k;
}

std::string kernel_name(const KernelSpec& k) {
  std::string base;
  switch (k.type) {
    case KernelType::kNearest: base = "nearest"; break;
    case KernelType::kTrilinear: base = "linear"; break;
    case KernelType::kTricubic: base = "cubic"; break;
    case KernelType::kBspline: base = "bspline"; break;
    case KernelType::kKaiserBessel: base = "kb" + std::to_string(k.width); break;
    case KernelType::kExpSemicircle: base = "es" + std::to_string(k.width); break;
  }
  const bool default_pre = is_window(k.type);
  if (k.premultiply != default_pre) base += k.premultiply ? "+pre" : "-pre";
  return base;
}

std::vector<std::string> kernel_names() {
  std::vector<std::string> names = {"nearest", "linear", "trilinear", "cubic", "tricubic", "bspline"};
  for (const char* p : {"kb", "es"})
    for (int w = kMinWindowWidth; w <= kMaxWindowWidth; ++w) names.push_back(p + std::to_string(w));
  return names;
}

double kernel_value(const KernelSpec& k, double q) {
  const double half = 0.5 * k.width;
  const double aq = std::abs(q);
  if (aq >= half) return 0;
  switch (k.type) {
    case KernelType::kNearest: return 1;
    case KernelType::kTrilinear: return 1 - aq;
    case KernelType::kTricubic: return keys(q);
    case KernelType::kBspline: return bspline3(q);
    case KernelType::kKaiserBessel: {
      const double beta = kb_beta(k), z = q / half;
      // (I0(beta sqrt(1 - z^2)) - 1) / integral, integral = W (sinh(beta) / beta - 1).
      return (std::cyl_bessel_i(0.0, beta * std::sqrt(1 - z * z)) - 1) /
             (k.width * (std::sinh(beta) / beta - 1));
    }
    case KernelType::kExpSemicircle: {
      const double beta = es_beta(k), z = q / half;
      return (std::exp(beta * (std::sqrt(1 - z * z) - 1)) - std::exp(-beta)) / es_norm(k.width, beta);
    }
  }
  return 0;
}

double kernel_transfer(const KernelSpec& k, double t) {
  switch (k.type) {
    case KernelType::kNearest: return sinc(t);
    case KernelType::kTrilinear: return std::pow(sinc(t), 2);
    case KernelType::kBspline: return std::pow(sinc(t), 4);
    case KernelType::kTricubic: {
      // 2 int_0^2 k(q) cos(2 pi q t) dq on the two polynomial pieces.
      const int pieces = 4 * std::max(1, static_cast<int>(std::ceil(std::abs(t))));
      auto f = [&](double q) { return keys(q) * std::cos(2 * kPi * q * t); };
      return 2 * (integrate(f, 0.0, 1.0, pieces) + integrate(f, 1.0, 2.0, pieces));
    }
    case KernelType::kKaiserBessel: {
      // W sinh(sqrt(beta^2 - a^2)) / sqrt(...) - W sinc(W t) (the pedestal), a = pi W t.
      const double beta = kb_beta(k), a = kPi * k.width * t;
      return (sinhc_sqrt(beta * beta - a * a) - sinc(k.width * t)) / (sinhc_sqrt(beta * beta) - 1);
    }
    case KernelType::kExpSemicircle: {
      const double beta = es_beta(k);
      return es_transfer_raw(k.width, beta, t) / es_norm(k.width, beta);
    }
  }
  return 0;
}

double spatial_weight(const KernelSpec& k, double t) {
  double w = 1;
  if (k.type == KernelType::kBspline) w = 3.0 / (2.0 + std::cos(2 * kPi * t));
  if (k.premultiply) {
    const double h = kernel_transfer(k, t);
    require(h > 1e-6, "premultiplication with " + kernel_name(k) + ": khat(" + std::to_string(t) +
                          ") = " + std::to_string(h) + " is too small to divide by");
    w /= h;
  }
  return w;
}

double kernel_beta(const KernelSpec& k) {
  if (k.type == KernelType::kKaiserBessel) return kb_beta(k);
  if (k.type == KernelType::kExpSemicircle) return es_beta(k);
  return 0;
}

bool same_spatial_weight(const KernelSpec& a, const KernelSpec& b) {
  const bool a_plain = !a.premultiply && a.type != KernelType::kBspline;
  const bool b_plain = !b.premultiply && b.type != KernelType::kBspline;
  if (a_plain || b_plain) return a_plain == b_plain;
  if (!a.premultiply && !b.premultiply) return true;  // both the B-spline prefilter alone
  return a.type == b.type && a.width == b.width && a.premultiply == b.premultiply &&
         std::abs(sigma_of(a) - sigma_of(b)) < 1e-9;
}

TapPolynomials make_tap_polynomials(const KernelSpec& k) {
  check_kernel(k);
  const int W = k.width;
  // Degree: the kernels' own on one tap interval (nearest 0, linear 1,
  // cubic and B-spline 3); W + 4 for the analytic windows.
  const int D = is_window(k.type) ? W + 4
                : k.type == KernelType::kNearest ? 0
                : k.type == KernelType::kTrilinear ? 1 : 3;
  TapPolynomials p;
  p.width = W;
  p.degree = D;
  p.coef.assign(static_cast<size_t>(D + 1) * W, 0.f);
  // Interpolation at the D + 1 Chebyshev-Lobatto nodes z_i = cos(pi i / D),
  // which include the ends delta = 0 and 1: a sample on the grid gets the
  // kernel's exact values (0 at the support edge), whatever the fit error
  // inside. Monomial coefficients from the Vandermonde system, solved in
  // double by Gaussian elimination with partial pivoting (condition ~1e5 for
  // D = 12, far below 1 / eps).
  const int n = D + 1;
  for (int j = 0; j < W; ++j) {
    std::vector<double> A(static_cast<size_t>(n) * n), rhs(n);
    for (int i = 0; i < n; ++i) {
      const double z = D == 0 ? 0.0 : std::cos(kPi * i / D);  // D = 0: the middle
      // g(z) = k(delta + W/2 - 1 - j), delta = (z + 1) / 2; at the ends the
      // limit from inside the tap's interval (nearest jumps at q = -1/2).
      const double delta = std::clamp(0.5 * (z + 1), 1e-15, 1.0 - 1e-15);
      rhs[i] = kernel_value(k, delta + 0.5 * W - 1 - j);
      double zp = 1;
      for (int d = 0; d < n; ++d, zp *= z) A[static_cast<size_t>(i) * n + d] = zp;
    }
    for (int c = 0; c < n; ++c) {
      int piv = c;
      for (int r = c + 1; r < n; ++r)
        if (std::abs(A[static_cast<size_t>(r) * n + c]) > std::abs(A[static_cast<size_t>(piv) * n + c])) piv = r;
      for (int d = 0; d < n; ++d) std::swap(A[static_cast<size_t>(c) * n + d], A[static_cast<size_t>(piv) * n + d]);
      std::swap(rhs[c], rhs[piv]);
      for (int r = c + 1; r < n; ++r) {
        const double f = A[static_cast<size_t>(r) * n + c] / A[static_cast<size_t>(c) * n + c];
        for (int d = c; d < n; ++d) A[static_cast<size_t>(r) * n + d] -= f * A[static_cast<size_t>(c) * n + d];
        rhs[r] -= f * rhs[c];
      }
    }
    for (int c = n - 1; c >= 0; --c) {
      double x = rhs[c];
      for (int d = c + 1; d < n; ++d) x -= A[static_cast<size_t>(c) * n + d] * rhs[d];
      rhs[c] = x / A[static_cast<size_t>(c) * n + c];
    }
    for (int d = 0; d < n; ++d) p.coef[static_cast<size_t>(d) * W + j] = static_cast<float>(rhs[d]);
  }
  return p;
}

}  // namespace fwvr
