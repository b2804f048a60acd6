#pragma once
// Window/level: the map from pixel values (line integrals, density x world
// length) to display grey g in [0, 1],
//   g = clamp((x - (level - window/2)) / window, 0, 1),   inverted: 1 - g,
// and its 8-bit display value round(255 g), which is what an 8-bit
// framebuffer stores for a fragment of colour g (GL's normalised fixed-point
// conversion). The fragment shader of gl_display.cpp evaluates the same
// formula in float; display_byte() is the reference the smoke test compares
// a screenshot with.

#include <cstdint>

#include "common/image.h"

namespace fwvr {

struct WindowLevel {
  double level = 0.5;   // centre of the window (pixel value units)
  double window = 1.0;  // width of the window (pixel value units), > 0
  bool invert = false;  // the paper's figures show inverted grey

  double low() const { return level - window / 2; }
  double high() const { return level + window / 2; }
};

// g in [0, 1] of value x (NaN maps to 0).
double display_grey(const WindowLevel& wl, double x);
// round(255 g).
uint8_t display_byte(const WindowLevel& wl, double x);

// The window spanning the image's finite minimum to maximum (the viewer's
// automatic window, also used by the smoke test on the headless image). A
// constant or empty image gets a window of width 1 around its value.
WindowLevel auto_window_level(const Image& image, bool invert = false);

// Interactive adjustments, in units of the current window so that they feel
// the same for any data range. Width stays within [kMinWindow, kMaxWindow].
inline constexpr double kMinWindow = 1e-9;
inline constexpr double kMaxWindow = 1e12;
// Scales the width by 2^steps (steps > 0 widens), keeping the level.
WindowLevel scale_window(const WindowLevel& wl, double steps);
// Moves the level by `fraction` of the width (fraction > 0 raises it).
WindowLevel shift_level(const WindowLevel& wl, double fraction);
// Mouse drag from the press (dx, dy in pixels, y down) relative to the window/
// level at the press: right widens (a full `extent` doubles it), down raises
// the level by one width per `extent` pixels (the radiology convention:
// dragging down darkens).
WindowLevel drag_window_level(const WindowLevel& at_press, double dx, double dy, double extent);

}  // namespace fwvr
