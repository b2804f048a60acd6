#pragma once
// DatasetRegistry: the volumes a streaming server serves, each held only as
// its padded spectrum (built once at start-up) plus the metadata a client
// needs. Datasets are addressed by name (common/wire.h name rule), never by
// path; paths appear only in the server's own configuration.
// The server's configuration file is read by CLI11 (server/cmd/fwvr_server.cpp,
// docs/operations.md).

#include <array>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "server/volume.h"
#include "server/method_choice.h"
#include "server/spectrum.h"

namespace fwvr {

struct Dataset {
  std::string name;
  std::array<int, 3> dims{0, 0, 0};
  std::array<double, 3> spacing{1, 1, 1};
  double value_min = 0, value_max = 0;
  Spectrum spectrum;
  std::vector<std::string> kernels;  // names the spectrum supports; first = the one it was built for
  double build_ms = 0;
  // Volume::direction: views arrive in patient coordinates (LPS) and are
  // mapped into the grid with to_volume_frame (common/geometry.h).
  std::array<double, 9> direction{1, 0, 0, 0, 1, 0, 0, 0, 1};
  // The method the spectrum was built with (server/method_choice.h) and its
  // predicted error: what a request's tolerance is checked against; the
  // volume's energy profile, to predict the error of another kernel the
  // spectrum supports; the tolerance the server was given for it (0: none).
  MethodChoice method{};
  VolumeProfile profile{};
  double tolerance = 0;

  // The default pixel of an M-pixel view: the fit (server/field_of_view.h);
  // the default M is default_image_size(dims, J) (common/geometry.h).
  double default_pixel(int size) const;
};

class DatasetRegistry {
 public:
  // Builds the spectrum of `volume` under `name` (checked by the name rule;
  // duplicates refused), or maps it from the spectrum cache folder
  // `cache_dir` when that holds it (server/spectrum_file.h; empty: no cache).
  // `progress` gets one line per step. Throws fwvr::Error.
  void add(std::string name, const Volume& volume, const SpectrumOptions& options,
           const std::function<void(const std::string&)>& progress = {}, const std::string& cache_dir = {});
  // The same with the method chosen by resolve_method (a tolerance, or the
  // options' method evaluated); progress also names the method.
  void add(std::string name, const Volume& volume, const SpectrumOptions& options, const MethodOptions& method,
           const std::function<void(const std::string&)>& progress = {}, const std::string& cache_dir = {});

  const Dataset* find(std::string_view name) const;
  const std::vector<std::unique_ptr<Dataset>>& datasets() const { return datasets_; }
  size_t bytes_held() const;

 private:
  std::vector<std::unique_ptr<Dataset>> datasets_;
};

// "NAME=VALUE" -> {NAME, VALUE}; throws fwvr::Error naming `what`.
std::pair<std::string, std::string> parse_named_value(const std::string& text, const std::string& what);

}  // namespace fwvr
