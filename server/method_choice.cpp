#include "server/method_choice.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <mutex>
#include <tuple>

#include "common/error.h"
#include "server/field_of_view.h"
#include "server/spectrum.h"
#include "server/volume.h"

namespace fwvr {
namespace {

constexpr double kDefaultPad = 0.2;       // the programs' --pad default (server/spectrum.h)
constexpr int kMaxReplica = 3;            // |j| <= 3 in E(t)
constexpr int kBoundSamples = 64;         // t samples on [0, 1/(2 sigma)] (E is even in t)
// sigma below which a fit view can reach the first copy: 1/2 + 1/sqrt(2).
const double kCleanSigma = 0.5 + 1 / std::sqrt(2.0);

// c_f (header): the largest achieved / model ratio of the calibration rows
// of fwvr-tolerance-bench, rounded up (docs/results.md, "Tolerance").
constexpr double kPlainConstant = 0.18;
constexpr double kBsplineConstant = 0.21;
constexpr double kKaiserBesselConstant = 0.19;
constexpr double kExpSemicircleConstant = 0.20;
// Cost model (header): fixed per-sample work in units of one gathered row,
// and the exponent of the padding's effect; fitted by the same bench.
constexpr double kCostFixedRows = 16;
constexpr double kCostPerDegree = 1.5;
constexpr double kCostPadExponent = 0.4;

// Degree of the tap polynomials (server/interpolation_kernel.h, make_tap_polynomials).
int tap_degree(const KernelSpec& k) {
  switch (k.type) {
    case KernelType::kNearest: return 0;
    case KernelType::kTrilinear: return 1;
    case KernelType::kTricubic:
    case KernelType::kBspline: return 3;
    case KernelType::kKaiserBessel:
    case KernelType::kExpSemicircle: return k.width + 4;
  }
  return 3;
}

bool is_window(KernelType t) { return t == KernelType::kKaiserBessel || t == KernelType::kExpSemicircle; }

// E(t) of the header for one axis.
// +inf where premultiplication is undefined (khat <= 1e-6 inside the object).
double axis_error_at(const KernelSpec& k, double t) {
  double w = 0;
  try {
    w = spatial_weight(k, t);
  } catch (const Error&) {
    return HUGE_VAL;
  }
  double e = std::abs(w * kernel_transfer(k, t) - 1);
  for (int j = 1; j <= kMaxReplica; ++j)
    e += std::abs(w * kernel_transfer(k, t + j)) + std::abs(w * kernel_transfer(k, t - j));
  return e;
}

std::vector<KernelSpec> candidate_kernels() {
  std::vector<KernelSpec> ks;
  for (const char* name : {"nearest", "linear", "cubic", "bspline"}) ks.push_back(parse_kernel(name));
  for (const char* family : {"es", "kb"})
    for (int w = 4; w <= 8; ++w) ks.push_back(parse_kernel(family + std::to_string(w)));
  return ks;
}

std::string sci(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2g", x);
  return b;
}

// x rounded up to 3 significant digits: a reachable eps quoted in a message
// is granted when asked for.
std::string sci_up(double x) {
  if (!(x > 0) || !std::isfinite(x)) return sci(x);
  const double step = std::pow(10.0, std::floor(std::log10(x)) - 2);
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", std::ceil(x / step * (1 - 1e-12)) * step);
  return b;
}

// The rule's order (header): cost, memory, ES before KB, error.
bool rule_less(const MethodChoice& a, const MethodChoice& b) {
  if (a.cost != b.cost) return a.cost < b.cost;
  if (a.bytes != b.bytes) return a.bytes < b.bytes;
  const bool a_kb = a.kernel.type == KernelType::kKaiserBessel, b_kb = b.kernel.type == KernelType::kKaiserBessel;
  const bool a_es = a.kernel.type == KernelType::kExpSemicircle, b_es = b.kernel.type == KernelType::kExpSemicircle;
  if ((a_es && b_kb) || (a_kb && b_es)) return a_es;
  return a.predicted_error < b.predicted_error;
}

void check_request(const MethodRequest& r) {
  require(std::isfinite(r.tolerance) && r.tolerance > 0 && r.tolerance < 1,
          "tolerance must be a number in (0, 1) (relative NRMSE), got " + sci(r.tolerance));
  require(r.pad < 0 || (std::isfinite(r.pad) && r.pad <= 4), "tolerance: pad must be in [0, 4]");
  require(std::isfinite(r.max_pad) && r.max_pad >= kPadCandidates[0] && r.max_pad <= 4,
          "tolerance: the largest padding allowed must be in [" + sci(kPadCandidates[0]) + ", 4], got " +
              sci(r.max_pad));
}

}  // namespace

namespace {

// E(t) at t_k = k / (2 sigma K), k = 0..K (E is even), memoised per kernel
// and axis oversampling.
const std::vector<double>& axis_error_samples(const KernelSpec& kernel, double axis_sigma) {
  static std::mutex mutex;
  static std::map<std::tuple<int, int, bool, double, double>, std::vector<double>> cache;
  const auto key = std::make_tuple(static_cast<int>(kernel.type), kernel.width, kernel.premultiply,
                                   kernel.oversampling, axis_sigma);
  {
    std::lock_guard<std::mutex> lock(mutex);
    if (auto it = cache.find(key); it != cache.end()) return it->second;
  }
  std::vector<double> e(kBoundSamples + 1);
  for (int k = 0; k <= kBoundSamples; ++k) e[k] = axis_error_at(kernel, 0.5 / axis_sigma * k / kBoundSamples);
  std::lock_guard<std::mutex> lock(mutex);
  return cache.emplace(key, std::move(e)).first->second;  // references into a std::map stay valid
}

}  // namespace

double axis_error_bound(const KernelSpec& kernel, double axis_sigma) {
  require(axis_sigma >= 1 && std::isfinite(axis_sigma), "error model: oversampling must be >= 1");
  const auto& e = axis_error_samples(kernel, axis_sigma);
  return *std::max_element(e.begin(), e.end());
}

double axis_error_model(const KernelSpec& kernel, int n, int p, const std::vector<double>* energy) {
  require(n > 0 && p >= n, "error model: padded length must be >= the volume's");
  const double sigma = double(p) / n;
  const auto& e = axis_error_samples(kernel, sigma);
  if (!energy || energy->empty()) {  // trapezoid mean of E^2 over [0, 1/(2 sigma)]
    double sum = 0;
    for (int k = 0; k <= kBoundSamples; ++k) sum += (k == 0 || k == kBoundSamples ? 0.5 : 1.0) * e[k] * e[k];
    return std::sqrt(sum / kBoundSamples);
  }
  require(static_cast<int>(energy->size()) == n, "error model: profile length differs from the volume's");
  double num = 0, den = 0;
  for (int i = 0; i < n; ++i) {
    // |centred index| / P in units of the sample step 1 / (2 sigma K).
    const double x = std::abs(i - n / 2) / double(p) * 2 * sigma * kBoundSamples;
    const int k = std::min(static_cast<int>(x), kBoundSamples - 1);
    const double f = std::min(x - k, 1.0);
    const double ek = e[k] + f * (e[k + 1] - e[k]);
    num += (*energy)[i] * ek * ek;
    den += (*energy)[i];
  }
  if (den <= 0) return axis_error_model(kernel, n, p, nullptr);
  return std::sqrt(num / den);
}

VolumeProfile volume_profile(const Volume& v) {
  VolumeProfile out;
  for (int a = 0; a < 3; ++a) out.energy[a].assign(v.dims[a], 0.0);
  for (int k = 0; k < v.dims[2]; ++k)
    for (int j = 0; j < v.dims[1]; ++j) {
      double row = 0;
      for (int i = 0; i < v.dims[0]; ++i) {
        const double f2 = double(v.at(i, j, k)) * v.at(i, j, k);
        out.energy[0][i] += f2;
        row += f2;
      }
      out.energy[1][j] += row;
      out.energy[2][k] += row;
    }
  return out;
}

double family_constant(KernelType type) {
  // Largest measured / model ratio of fwvr-tolerance-bench's calibration
  // rows, rounded up (docs/results.md, "Tolerance"): the measurement, not a fit.
  switch (type) {
    case KernelType::kNearest:
    case KernelType::kTrilinear:
    case KernelType::kTricubic: return kPlainConstant;
    case KernelType::kBspline: return kBsplineConstant;
    case KernelType::kKaiserBessel: return kKaiserBesselConstant;
    case KernelType::kExpSemicircle: return kExpSemicircleConstant;
  }
  return 1;
}

double interpolation_model(const KernelSpec& kernel, const std::array<int, 3>& dims, const std::array<int, 3>& padded,
                           const VolumeProfile* profile) {
  double sigma = 1e300;
  for (int i = 0; i < 3; ++i) sigma = std::min(sigma, double(padded[i]) / dims[i]);
  KernelSpec k = kernel;
  if (k.oversampling <= 0) k.oversampling = sigma;
  double sum = 0;
  for (int i = 0; i < 3; ++i) sum += axis_error_model(k, dims[i], padded[i], profile ? &profile->energy[i] : nullptr);
  return sum;
}

double predicted_interpolation_error(const KernelSpec& kernel, const std::array<int, 3>& dims,
                                     const std::array<int, 3>& padded, const VolumeProfile* profile) {
  return family_constant(kernel.type) * interpolation_model(kernel, dims, padded, profile);
}

double predicted_storage_error(SpectrumStorage storage, const std::array<int, 3>& padded) {
  // Float rounding of the r2c FFT: relative rms ~ 2^-24 sqrt(log2 of its size).
  const double fft = std::ldexp(1.0, -24) * std::sqrt(std::log2(double(padded[0]) * padded[1] * padded[2]));
  switch (storage) {
    case SpectrumStorage::kFloat32: return fft;
    case SpectrumStorage::kHalf: return fft + std::ldexp(1.0, -11) / std::sqrt(8 * std::log(2.0));
    case SpectrumStorage::kInt16: return -1;
  }
  return -1;
}

double view_cost(const KernelSpec& kernel, const std::array<int, 3>& dims, const std::array<int, 3>& padded) {
  const double spread = std::cbrt(double(padded[0]) / dims[0] * padded[1] / dims[1] * padded[2] / dims[2]);
  const double w = kernel.width;
  return (w * w + kCostFixedRows + kCostPerDegree * (tap_degree(kernel) + 1)) * std::pow(spread, kCostPadExponent);
}

MethodChoice evaluate_method(const std::array<int, 3>& dims, const KernelSpec& kernel, double pad,
                             SpectrumStorage storage, const VolumeProfile* profile) {
  check_kernel(kernel);
  MethodChoice c;
  c.pad = pad;
  c.storage = storage;
  c.padded = padded_dims_for(dims, pad);
  double sigma = 1e300;
  for (int i = 0; i < 3; ++i) sigma = std::min(sigma, double(c.padded[i]) / dims[i]);
  c.kernel = kernel;
  if (c.kernel.oversampling <= 0) c.kernel.oversampling = sigma;
  c.beta = kernel_beta(c.kernel);
  c.interpolation_error = predicted_interpolation_error(c.kernel, dims, c.padded, profile);
  c.storage_error = predicted_storage_error(storage, c.padded);
  c.predicted_error = c.interpolation_error + std::max(c.storage_error, 0.0);
  c.cost = view_cost(c.kernel, dims, c.padded);
  c.bytes = spectrum_stored_bytes(c.padded, storage);
  return c;
}

std::vector<MethodChoice> method_candidates(const std::array<int, 3>& dims, const MethodRequest& r) {
  check_request(r);
  require(dims[0] > 0 && dims[1] > 0 && dims[2] > 0, "tolerance: empty volume");
  std::vector<double> pads;
  if (r.pad >= 0) pads.push_back(r.pad);
  else
    for (double p : kPadCandidates)
      if (p <= r.max_pad + 1e-12) pads.push_back(p);
  std::vector<SpectrumStorage> storages;
  if (r.storage) storages.push_back(*r.storage);
  else
    storages = {SpectrumStorage::kFloat32, SpectrumStorage::kHalf};
  const std::vector<KernelSpec> kernels = r.kernel ? std::vector<KernelSpec>{*r.kernel} : candidate_kernels();
  size_t limit = r.memory_limit;
  if (limit == 0 && r.pad < 0) limit = spectrum_stored_bytes(padded_dims_for(dims, kDefaultPad), SpectrumStorage::kFloat32);

  std::vector<MethodChoice> out;
  std::vector<std::array<int, 3>> seen;  // pads that round to the same padded dims: the smallest only
  for (double pad : pads) {
    const std::array<int, 3> padded = padded_dims_for(dims, pad);
    if (std::find(seen.begin(), seen.end(), padded) != seen.end()) continue;
    seen.push_back(padded);
    for (SpectrumStorage storage : storages)
      for (const KernelSpec& k : kernels) {
        MethodChoice c = evaluate_method(dims, k, pad, storage, r.profile ? &*r.profile : nullptr);
        bool clean = true;
        if (!suppresses_replicas(c.kernel, c.kernel.oversampling) && !r.kernel && r.pad < 0)
          for (int i = 0; i < 3; ++i) clean = clean && double(c.padded[i]) / dims[i] >= kCleanSigma;
        // Two-byte storage only where its error is <= eps / 3 (int16: unknown
        // before the build, so only when asked for; checked after it).
        const bool storage_ok = r.storage.has_value() || c.storage == SpectrumStorage::kFloat32 ||
                                (c.storage_error >= 0 && c.storage_error <= r.tolerance / 3);
        c.meets = clean && storage_ok && (limit == 0 || c.bytes <= limit) && c.predicted_error <= r.tolerance;
        out.push_back(c);
      }
  }
  std::stable_sort(out.begin(), out.end(), rule_less);
  return out;
}

MethodChoice choose_method(const std::array<int, 3>& dims, const MethodRequest& r) {
  const std::vector<MethodChoice> all = method_candidates(dims, r);
  for (const MethodChoice& c : all)
    if (c.meets) return c;
  // The best reachable: lowest predicted error within the memory limit.
  size_t limit = r.memory_limit;
  if (limit == 0 && r.pad < 0) limit = spectrum_stored_bytes(padded_dims_for(dims, kDefaultPad), SpectrumStorage::kFloat32);
  const MethodChoice* best = nullptr;
  for (const MethodChoice& c : all)
    if ((limit == 0 || c.bytes <= limit) && (!best || c.predicted_error < best->predicted_error)) best = &c;
  std::string text = "tolerance " + sci(r.tolerance) + " cannot be met";
  if (limit) text += " within the memory limit of " + sci(limit / 1048576.0) + " MiB";
  if (r.pad >= 0) text += " at pad " + sci(r.pad);
  else text += " with pad <= " + sci(r.max_pad);
  if (r.kernel) text += " with kernel " + kernel_name(*r.kernel);
  if (best)
    text += ": best reachable " + sci_up(best->predicted_error) + " (" + describe(*best) +
            "); raise --spectrum-memory or --max-pad, or ask for a larger --tolerance";
  else
    text += ": no method fits (raise --spectrum-memory)";
  throw Error(text);
}

void check_measured_storage(MethodChoice& c, double measured, double tolerance) {
  // Two-byte storage only: float32's rounding is the prediction's floor and
  // is not measured. A spectrum mapped from the cache carries the error its
  // build measured (server/spectrum_file.h, version 2), so it is checked as a
  // built one is.
  if (c.storage == SpectrumStorage::kFloat32) return;
  c.storage_error = measured;
  c.predicted_error = c.interpolation_error + measured;
  if (tolerance > 0)
    require(measured <= tolerance / 3, "tolerance " + sci(tolerance) + ": " + storage_name(c.storage) +
                                           " storage measured a relative error of " + sci(measured) +
                                           ", above tolerance / 3; use --storage float");
}

MethodChoice resolve_method(const Volume& volume, const MethodOptions& o, SpectrumOptions& spectrum) {
  const VolumeProfile profile = volume_profile(volume);
  MethodChoice c;
  if (o.tolerance > 0) {
    MethodRequest r;
    r.tolerance = o.tolerance;
    r.max_pad = o.max_pad;
    r.memory_limit = o.memory_limit;
    r.profile = profile;
    if (o.pad_fixed) r.pad = spectrum.pad;
    if (o.kernel_fixed) r.kernel = spectrum.kernel;
    if (o.storage_fixed) r.storage = spectrum.storage;
    c = choose_method(volume.dims, r);
  } else {
    c = evaluate_method(volume.dims, spectrum.kernel, spectrum.pad, spectrum.storage, &profile);
  }
  spectrum.pad = c.pad;
  spectrum.kernel = c.kernel;
  spectrum.kernel.oversampling = 0;  // the build's own sigma, which is the one c was tuned to
  spectrum.storage = c.storage;
  return c;
}

std::string describe(const MethodChoice& c) {
  char b[320];
  char beta[32] = "";
  if (is_window(c.kernel.type)) std::snprintf(beta, sizeof beta, " (beta %.2f)", c.beta);
  std::snprintf(b, sizeof b,
                "%s%s @ pad %.2f %s, padded %d x %d x %d, predicted error %.2g, cost %.1f, %.1f MiB",
                kernel_name(c.kernel).c_str(), beta, c.pad, storage_name(c.storage).c_str(), c.padded[0],
                c.padded[1], c.padded[2], c.predicted_error, c.cost, c.bytes / 1048576.0);
  return b;
}

}  // namespace fwvr
