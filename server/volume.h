#pragma once
// Volume: a scalar field on a regular grid, the input of preprocessing.
// Voxel (i, j, k) is data[i + Nx (j + Ny k)] (x fastest, as NRRD, NIfTI and
// MetaImage store it) and sits at the volume-frame position
// ((i - Nx/2) sx, ...) with integer division (see common/geometry.h).
// Values are densities in the file's units (CT numbers, MR intensity);
// spacing in world units (mm).
// Orientation: `direction` holds, column by column, the unit vector of each
// grid axis in patient coordinates (LPS, as ITK and 3D Slicer use them:
// +x left, +y posterior, +z superior), orthonormal (read_volume refuses
// anything else); a point at volume-frame position p is at patient
// position D p (about the volume's centre; `origin`, the patient position
// of voxel (0, 0, 0), is kept for reference, views are centred on the
// volume). Views are given in patient coordinates and mapped into the
// volume frame with D^T (to_volume_frame, common/geometry.h).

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
  // D, row-major: D[3 r + c] = component r of the direction of grid axis c.
  std::array<double, 9> direction{1, 0, 0, 0, 1, 0, 0, 0, 1};
  std::array<double, 3> origin{0, 0, 0};         // patient position of voxel (0, 0, 0), mm
  std::string modality;                          // DICOM (0008,0060), e.g. "CT"; empty for other files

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
};

}  // namespace fwvr
