#pragma once
// The default field of view and the replica check, shared by fwvr-render and
// the server (docs/architecture.md, "Field of view").
//
// Fit: an M-pixel image shows the whole volume along its largest extent,
//   s = max_i N_i s_i / M  (world units per pixel),
// the default of every program (the client's --fit, the viewer's zoom 1).
// A view along an axis shows the whole grid; an oblique one may cut the
// corners of the bounding box (never more than the box's corners: the
// field of view is at least as wide as every extent).
//
// Replicas: the padded spectrum is the DFT of the volume repeated with
// period P_i s_i along each grid axis (server/spectrum.h); the kernel weighs
// the copies by khat (server/interpolation_kernel.h). In the volume frame
// (u, v the screen axes mapped by to_volume_frame), the picture reaches
//   h_i = (M s / 2) (|u_i| + |v_i|)
// from the centre along axis i, and the first copy starts at
//   r_i = (P_i - N_i / 2) s_i.
// A view with h_i > r_i for some axis puts a copy into the picture. It is
// refused unless the kernel suppresses copies: Kaiser-Bessel or ES,
// premultiplied, W >= 6 at oversampling sigma >= 1.2 (the default padding),
// whose peak ghost with a field of view of twice the volume (past the
// period) measured 1.3e-4 (kb6) and 3.4e-4 (es6) of the object's maximum,
// below the 1e-3 of "invisible"; W = 5 measured 1.1e-3 and is refused
// (docs/results.md, "The default method"; bench/stability_bench.cpp,
// default_method.csv).

#include <array>

#include "common/geometry.h"
#include "server/interpolation_kernel.h"
#include "server/spectrum.h"

namespace fwvr {

// s of the fit: max_i N_i s_i / M.
double fit_pixel(const std::array<int, 3>& dims, const std::array<double, 3>& spacing, int size);

// True when `kernel` (resolved or not) on a spectrum of oversampling sigma
// keeps the copies below 1e-3 of the object's maximum (rule above).
bool suppresses_replicas(const KernelSpec& kernel, double sigma);

// What the replica check needs of a spectrum: N, P, s and the padding it
// was asked for. Known before the spectrum is built (planned_period), so
// fwvr-render refuses a ghosted view before it spends the FFT on it.
struct Period {
  std::array<int, 3> dims{};     // N
  std::array<int, 3> padded{};   // P
  std::array<double, 3> spacing{};
  double pad = 0;
  double oversampling() const;   // sigma = min_i P_i / N_i, as Spectrum::oversampling
};
Period period_of(const Spectrum& spectrum);
// P as Spectrum::build will choose it for this volume and pad.
Period planned_period(const std::array<int, 3>& dims, const std::array<double, 3>& spacing, double pad);

// Throws fwvr::Error when the view (basis in the volume frame, M, s) shows a
// copy of the volume with `kernel` (rule above); the message names the
// axis, the field of view and the period, and the ways out: --fit or a
// smaller field of view, a larger --pad, or es6/kb6.
void check_field_of_view(const Period& period, const KernelSpec& kernel, const ViewBasis& volume_basis, int size,
                         double pixel);
inline void check_field_of_view(const Spectrum& spectrum, const KernelSpec& kernel, const ViewBasis& volume_basis,
                                int size, double pixel) {
  check_field_of_view(period_of(spectrum), kernel, volume_basis, size, pixel);
}

}  // namespace fwvr
