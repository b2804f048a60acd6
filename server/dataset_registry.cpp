#include "server/dataset_registry.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include "common/error.h"
#include "common/timing.h"
#include "common/wire.h"
#include "server/field_of_view.h"
#include "server/interpolation_kernel.h"
#include "server/spectrum_file.h"

namespace fwvr {

double Dataset::default_pixel(int size) const { return fit_pixel(dims, spacing, size); }

void DatasetRegistry::add(std::string name, const Volume& volume, const SpectrumOptions& options,
                          const std::function<void(const std::string&)>& progress, const std::string& cache_dir) {
  add(std::move(name), volume, options, MethodOptions{}, progress, cache_dir);
}

void DatasetRegistry::add(std::string name, const Volume& volume, const SpectrumOptions& given,
                          const MethodOptions& method, const std::function<void(const std::string&)>& progress,
                          const std::string& cache_dir) {
  SpectrumOptions options = given;
  MethodChoice choice = resolve_method(volume, method, options);
  require(valid_dataset_name(name), "dataset name '" + name + "' breaks the rule [A-Za-z0-9_.-]{1,64} without '..'");
  require(find(name) == nullptr, "dataset '" + name + "' is given twice");
  require(volume.voxel_count() > 0 && volume.data.size() == volume.voxel_count(),
          "dataset '" + name + "': empty or inconsistent volume");
  const auto t0 = std::chrono::steady_clock::now();
  if (progress) {
    progress("dataset " + name + ": " + std::to_string(volume.dims[0]) + "x" +
             std::to_string(volume.dims[1]) + "x" + std::to_string(volume.dims[2]) +
             ", building spectrum (kernel " + kernel_name(options.kernel) + ", storage " +
             storage_name(options.storage) + ")");
  }
  const auto [lo, hi] = std::minmax_element(volume.data.begin(), volume.data.end());
  SpectrumSource source = SpectrumSource::kBuilt;
  const std::string label = "dataset " + name + ": ";
  Spectrum spectrum = cache_dir.empty() ? Spectrum::build(volume, options)
                                        : cached_spectrum(volume, options, cache_dir,
                                                          [&](const std::string& line) {
                                                            if (progress) progress(label + line);
                                                          },
                                                          &source);
  auto d = std::make_unique<Dataset>(
      Dataset{std::move(name), volume.dims, volume.spacing, *lo, *hi, std::move(spectrum), {}, 0});
  d->direction = volume.direction;
  check_measured_storage(choice, d->spectrum.storage_error(), method.tolerance);
  d->method = choice;
  d->profile = volume_profile(volume);
  d->tolerance = method.tolerance;
  if (progress)
    progress("dataset " + d->name + ": method " + describe(choice) +
             (method.tolerance > 0 ? " (tolerance " + std::to_string(method.tolerance) + ")" : " (as given)"));
  d->build_ms = ms_since(t0);
  d->kernels.push_back(kernel_name(options.kernel));
  for (const std::string& base : kernel_names()) {
    for (const std::string& variant : {base, base + "+pre", base + "-pre"}) {
      const KernelSpec k = parse_kernel(variant);
      const std::string canonical = kernel_name(k);
      if (d->spectrum.supports(k) &&
          std::find(d->kernels.begin(), d->kernels.end(), canonical) == d->kernels.end()) {
        d->kernels.push_back(canonical);
      }
    }
  }
  if (progress) {
    const auto& p = d->spectrum.padded_dims();
    std::ostringstream line;
    line << "dataset " << d->name << ": spectrum " << p[0] << "x" << p[1] << "x" << p[2] << ", "
         << d->spectrum.bytes_held() / (1024.0 * 1024.0) << " MiB, " << d->build_ms << " ms"
         << (source == SpectrumSource::kMapped  ? " (mapped from the spectrum cache)"
             : source == SpectrumSource::kSaved ? " (built, saved to the spectrum cache)"
                                                : "");
    progress(line.str());
  }
  datasets_.push_back(std::move(d));
}

const Dataset* DatasetRegistry::find(std::string_view name) const {
  for (const auto& d : datasets_) {
    if (d->name == name) return d.get();
  }
  return nullptr;
}

size_t DatasetRegistry::bytes_held() const {
  size_t total = 0;
  for (const auto& d : datasets_) total += d->spectrum.bytes_held();
  return total;
}

std::pair<std::string, std::string> parse_named_value(const std::string& text, const std::string& what) {
  const size_t eq = text.find('=');
  require(eq != std::string::npos && eq > 0 && eq + 1 < text.size(),
          what + ": expected NAME=VALUE, got '" + text + "'");
  return {text.substr(0, eq), text.substr(eq + 1)};
}

}  // namespace fwvr
