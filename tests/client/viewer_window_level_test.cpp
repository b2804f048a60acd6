// Window/level: the display map and its 8-bit value, the automatic window,
// and the interactive adjustments.

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "client/viewer/window_level.h"

using namespace fwvr;

TEST_CASE("display_grey maps the window linearly and clamps outside", "[viewer]") {
  const WindowLevel wl{10, 4, false};  // [8, 12]
  CHECK(display_grey(wl, 8) == 0);
  CHECK(display_grey(wl, 12) == 1);
  CHECK(display_grey(wl, 10) == Approx(0.5));
  CHECK(display_grey(wl, 9) == Approx(0.25));
  CHECK(display_grey(wl, -100) == 0);
  CHECK(display_grey(wl, 100) == 1);
  CHECK(display_grey(wl, std::numeric_limits<double>::quiet_NaN()) == 0);
  WindowLevel inv = wl;
  inv.invert = true;
  CHECK(display_grey(inv, 9) == Approx(0.75));
  CHECK(display_grey(inv, 100) == 0);
}

TEST_CASE("display_byte rounds to the nearest of 256 levels", "[viewer]") {
  const WindowLevel wl{127.5, 255, false};  // [0, 255]: byte = round(x)
  for (int i = 0; i <= 255; ++i) CHECK(display_byte(wl, i) == i);
  CHECK(display_byte(wl, 10.49) == 10);
  CHECK(display_byte(wl, 10.51) == 11);
  CHECK(display_byte(wl, 1e9) == 255);
}

TEST_CASE("auto_window spans the finite range of the image", "[viewer]") {
  Image img(3, 2);
  img.pixels = {1, 5, -3, std::numeric_limits<float>::infinity(), 2, 0};
  const WindowLevel wl = auto_window_level(img, true);
  CHECK(wl.low() == Approx(-3));
  CHECK(wl.high() == Approx(5));
  CHECK(wl.invert);
  Image flat(2, 2);
  for (auto& p : flat.pixels) p = 7;
  CHECK(auto_window_level(flat).window == 1);
  CHECK(auto_window_level(flat).level == 7);
  CHECK(auto_window_level(Image{}).window == 1);
}

TEST_CASE("window adjustments are relative and bounded", "[viewer]") {
  const WindowLevel wl{10, 4, false};
  CHECK(scale_window(wl, 1).window == Approx(8));
  CHECK(scale_window(wl, -2).window == Approx(1));
  CHECK(scale_window(wl, 1).level == 10);
  CHECK(scale_window(wl, -1000).window == kMinWindow);
  CHECK(shift_level(wl, 0.25).level == Approx(11));
  // Drag: a full extent to the right doubles the width, a full extent down
  // raises the level by one (press-time) width.
  const WindowLevel d = drag_window_level(wl, 200, 100, 200);
  CHECK(d.window == Approx(8));
  CHECK(d.level == Approx(12));
  CHECK(drag_window_level(wl, 0, 0, 200).window == wl.window);
}
