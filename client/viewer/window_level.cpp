#include "client/viewer/window_level.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace fwvr {

double display_grey(const WindowLevel& wl, double x) {
  if (std::isnan(x)) return 0;
  const double g = std::clamp((x - wl.low()) / wl.window, 0.0, 1.0);
  return wl.invert ? 1 - g : g;
}

uint8_t display_byte(const WindowLevel& wl, double x) {
  return static_cast<uint8_t>(std::lround(255 * display_grey(wl, x)));
}

WindowLevel auto_window_level(const Image& image, bool invert) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (float p : image.pixels)
    if (std::isfinite(p)) {
      lo = std::min(lo, static_cast<double>(p));
      hi = std::max(hi, static_cast<double>(p));
    }
  WindowLevel wl;
  wl.invert = invert;
  if (!(lo <= hi)) return wl;
  wl.level = (lo + hi) / 2;
  wl.window = hi - lo > kMinWindow ? hi - lo : 1.0;
  return wl;
}

WindowLevel scale_window(const WindowLevel& wl, double steps) {
  WindowLevel out = wl;
  out.window = std::clamp(wl.window * std::exp2(steps), kMinWindow, kMaxWindow);
  return out;
}

WindowLevel shift_level(const WindowLevel& wl, double fraction) {
  WindowLevel out = wl;
  out.level = wl.level + fraction * wl.window;
  return out;
}

WindowLevel drag_window_level(const WindowLevel& at_press, double dx, double dy, double extent) {
  const double e = extent > 0 ? extent : 1.0;
  WindowLevel out = scale_window(at_press, dx / e);
  out.level = at_press.level + dy / e * at_press.window;
  return out;
}

}  // namespace fwvr
