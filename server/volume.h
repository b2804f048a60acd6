#pragma once
// Volume: a scalar field on a regular grid, the input of preprocessing.
// Voxel (i, j, k) is data[i + Nx (j + Ny k)] (x fastest, as NRRD, NIfTI and
// MetaImage store it) and sits at world position ((i - Nx/2) sx, ...) with
// integer division (see common/geometry.h). Values are densities in the
// file's units (CT numbers, MR intensity); spacing in world units (mm).

#include <algorithm>
#include <array>
#include <cstddef>
#include <string>
#include <vector>

namespace fwvr {

struct Volume {
  std::array<int, 3> dims{0, 0, 0};             // Nx, Ny, Nz
  std::array<double, 3> spacing{1.0, 1.0, 1.0};  // sx, sy, sz (world units per voxel)
  std::vector<float> data;                       // Nx * Ny * Nz values, x fastest
  std::string name;                              // for messages and logs

  size_t voxel_count() const {
    return static_cast<size_t>(dims[0]) * dims[1] * dims[2];
  }
  size_t index(int i, int j, int k) const {
    return static_cast<size_t>(i) + static_cast<size_t>(dims[0]) * (j + static_cast<size_t>(dims[1]) * k);
  }
  float at(int i, int j, int k) const { return data[index(i, j, k)]; }
  float& at(int i, int j, int k) { return data[index(i, j, k)]; }
  double voxel_volume() const { return spacing[0] * spacing[1] * spacing[2]; }
  int max_dim() const { return std::max(dims[0], std::max(dims[1], dims[2])); }
  double min_spacing() const { return std::min(spacing[0], std::min(spacing[1], spacing[2])); }
};

}  // namespace fwvr
