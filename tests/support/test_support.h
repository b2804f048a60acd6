#pragma once
// Helpers shared by the test files (header-only; not a test binary itself).

#include <unistd.h>

#include <array>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <random>
#include <string>
#include <system_error>
#include <vector>

#include "common/error.h"
#include "server/volume.h"
#include "server/interpolation_kernel.h"
#include "server/spectrum.h"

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

// The spectrum of `v` for `kernel` (parse_kernel name) at padding `pad`,
// built on two threads.
inline Spectrum build_spectrum(const Volume& v, const std::string& kernel, double pad,
                               SpectrumStorage storage = SpectrumStorage::kFloat32) {
  SpectrumOptions o;
  o.pad = pad;
  o.kernel = parse_kernel(kernel);
  o.storage = storage;
  o.threads = 2;
  return Spectrum::build(v, o);
}

using Bytes = std::vector<unsigned char>;

inline Bytes read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return Bytes(std::istreambuf_iterator<char>(in), {});
}

// Throws fwvr::Error when the file cannot be written.
inline void write_file(const std::string& path, const Bytes& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  require(out.good(), "test: cannot write " + path);
}

// The message of the fwvr::Error that f() throws; "" when it throws none.
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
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
