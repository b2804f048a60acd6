#pragma once
// ViewSettings: the part of the viewer's state that decides what is requested
// from the server, and the pure rules that turn the window into a request.
//
// Every requested image covers the whole volume: M s = extent (the largest
// N_i s_i, the server's "fit"). It has to: the image is an inverse DFT of M
// slice samples spaced 1 / (M s) apart in frequency, so it is periodic with
// period M s, and an object wider than M s wraps around onto itself. And s
// never goes below the finest voxel spacing: finer samples reach past the
// spectrum's Nyquist frequency, where the periodic spectrum repeats, and the
// image fills with aliased copies.
//
// Zoom therefore changes the pixel size through M: the volume is shown
// across A zoom screen pixels (A = the 1:1 image size of the image area), so
// the server is asked for M = A zoom pixels (a multiple of 2^(J+1), at most
// the maximum size and at most extent / finest spacing), s = extent / M. The
// viewer shows the image at A zoom pixels, centred and cropped to the area:
// one texel per pixel at zoom 1 when the voxels are fine enough, magnified
// with linear filtering beyond. Since the displayed size follows each
// stage's own M s and the current zoom, a zoom or resize shows at once on the
// old stage while the new request is on its way. Resizing keeps the zoom: the
// picture scales with the window.

#include <array>
#include <string>

#include "client/viewer/arcball.h"
#include "common/geometry.h"  // volume_extent, finest_spacing
#include "common/wavelet_filters.h"

namespace fwvr {

inline constexpr double kZoomStep = 1.189207115002721;  // 2^(1/4)
inline constexpr double kMinZoom = 0.125;
inline constexpr double kMaxZoom = 64;

struct ViewSettings {
  ViewOrientation orientation;  // current direction and up
  ViewOrientation home;         // what reset returns to
  double zoom = 1;              // 1 = fit the volume's largest extent
  int levels = 3;               // J asked for (clamped per view by allowed_levels)
  Wavelet wavelet = kDefaultWavelet;
  std::string kernel;           // "" = the dataset's default
  double tolerance = 0;         // NRMSE each view must meet (--tolerance); 0 = none
};

// Zoom after `steps` presses of + (negative: -), within [kMinZoom, kMaxZoom].
double zoom_by(double zoom, int steps);

// Image size M for an image area of width x height pixels: the largest
// multiple of `multiple` (even, >= 2) not above the area's shorter side nor
// `max_size` (0 = no limit); never below `multiple`.
int image_size_for_area(int width, int height, int multiple, int max_size);

// What to request for an image area and zoom (see above). `multiple` =
// 2^(J+1), so that the coarsest band L_J = M / 2^J is even; finest_spacing 0
// = no limit.
struct ImagePlan {
  int size = 0;            // M
  double pixel_size = 0;   // s; 0 = let the server fit (extent unknown)
};
ImagePlan plan_image(int area_width, int area_height, int multiple, int max_size, double extent,
                     double finest_spacing, double zoom);

// Screen pixels of a stage of size M and pixel size s when `fov` world units
// span `area_size` pixels (fov = extent / zoom): round(M s area_size / fov);
// M when the field of view is unknown.
int display_size_for(int size, double pixel_size, int area_size, double fov);

// J for a request: `wanted` limited by the wavelet's limit at this size
// (wavelet_max_levels) and the server's (server_max; 0 = none), at least 0.
int allowed_levels(int wanted, int wavelet_max_levels, int server_max);

// Key R: back to the start view (`start`'s home orientation, its zoom and J),
// keeping the wavelet and kernel chosen since. Whatever a refused request or
// the level keys left in `current` (a J the server cut, a deep zoom), this
// is what the next request asks for.
ViewSettings reset_view(const ViewSettings& current, const ViewSettings& start);

// The level keys: L steps J by `step` (+1, or -1 with shift) through
// 1..max_levels, wrapping. J = 0 (plain FVR, one band) is not offered: the
// server streams Fourier-wavelet bands only (levels >= 1, docs/protocol.md).
int cycle_levels(int levels, int step, int max_levels);

}  // namespace fwvr
