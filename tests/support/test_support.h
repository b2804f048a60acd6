#pragma once
// Helpers shared by the test files (header-only; not a test binary itself).

#include <unistd.h>

#include <array>
#include <filesystem>
#include <random>
#include <string>
#include <system_error>

#include "common/volume.h"

namespace fwvr::testing {

// Uniform random values in [0, 1) from std::mt19937(seed): a volume with
// energy at every frequency, so no interpolation error hides.
inline Volume random_volume(std::array<int, 3> dims, std::array<double, 3> spacing, unsigned seed) {
  Volume v;
  v.dims = dims;
  v.spacing = spacing;
  v.name = "random";
  v.data.resize(v.voxel_count());
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> uni(0.f, 1.f);
  for (float& x : v.data) x = uni(rng);
  return v;
}

// A fresh folder per test case (<tmp>/<prefix>_<tag>_<pid>), removed at the end.
struct TempDir {
  std::filesystem::path dir;
  TempDir(const std::string& prefix, const std::string& tag) {
    dir = std::filesystem::temp_directory_path() / (prefix + "_" + tag + "_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::string operator/(const std::string& name) const { return (dir / name).string(); }
};

}  // namespace fwvr::testing
