#pragma once
// The slice samples a gather computes: those of the M x M view's half plane
// (rows r = 0..M, columns m1 = 0..M/2, as extract_slice lays them out) whose
// index kappa_i = P_i (m1 u_i + (r - M/2) v_i) / (M s) lies in the spectrum's
// cell, |kappa_i| <= P_i / 2 (unit voxel spacing); the others are zeros and
// cost no gather. fwvr-slice-bench and fwvr-gather-profile-bench divide by it.

#include <array>
#include <cmath>

#include "server/slice_extractor.h"

namespace fwvr {

inline double in_cell_samples(const std::array<int, 3>& P, const SliceRequest& rq) {
  const int M = rq.size;
  double in_cell = 0;
  for (int r = 0; r <= M; ++r)
    for (int m1 = 0; m1 <= M / 2; ++m1) {
      bool in = true;
      for (int i = 0; i < 3; ++i) {
        const double kappa = P[i] * (m1 * rq.basis.u[i] + (r - M / 2) * rq.basis.v[i]) / (M * rq.pixel);
        in = in && std::abs(kappa) <= 0.5 * P[i];
      }
      in_cell += in;
    }
  return in_cell;
}

}  // namespace fwvr
