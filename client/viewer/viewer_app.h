#pragma once
// run_viewer: the fwvr-viewer window. One GLFW window, an OpenGL 3.3 core
// context and a ViewSource; the loop turns mouse and keys into view requests
// (interacting requests while the left button drags, throttled; one settled
// request on release and after every other change), shows each arriving
// stage, and draws the status bar. Controls and behaviour: docs/viewer.md.

#include <optional>
#include <string>

#include "client/viewer/view_settings.h"
#include "client/viewer/view_source.h"
#include "client/viewer/window_level.h"

namespace fwvr {

struct ViewerOptions {
  ViewSettings view;                // start direction/up (also the reset view), J, wavelet, kernel
  int window_width = 800;           // initial window size, screen coordinates
  int window_height = 840;
  int max_image_size = 1024;        // upper bound on M (the server may lower it further)
  double max_requests_per_second = 20;  // interacting requests while dragging
  bool invert = false;              // start with inverted grey
  std::optional<WindowLevel> window_level;  // fixed start window; none = automatic
  int hud_scale = 0;                // screen pixels per font pixel; 0 = by window width
  std::string save_prefix = "fwvr_view";    // S writes <prefix>_r<request>_s<stage>.exr

  // Unattended run (the smoke test): after the stage `exit_after_stage` of
  // the first request (-1 = its final stage) has been drawn, read the image
  // area back, write it to `screenshot` (display grey in [0, 1], via
  // common/image_io.h), and return 0; return 1 after `timeout_s` without it.
  std::string screenshot;
  bool screenshot_window = false;   // the whole framebuffer, status bar included
  int exit_after_stage = -1;
  double timeout_s = 60;
};

// Runs the window until the user quits (or the unattended run ends). Returns
// the exit code; throws fwvr::Error when no window or GL 3.3 context can be
// made, and lets the source's errors through.
int run_viewer(const ViewerOptions& options, ViewSource& source);

}  // namespace fwvr
