// fwvr-viewer: the interactive viewer. Parses options into ViewerOptions and
// the connection settings, connects (StreamViewSource over the stream
// client), and runs the window (client/viewer/viewer_app.h). Exit codes: 0
// success, 2 bad input (flags, refused by the server), 1 anything else
// (including an unattended run that timed out).

#include <cstdio>
#include <iostream>
#include <string>

#include "client/viewer/stream_view_source.h"
#include "client/viewer/viewer_app.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/geometry.h"

namespace {

using namespace fwvr;

void print_help() {
  std::cout <<
R"(fwvr-viewer: interactive, progressive X-ray views from an fwvr-server.

Connection:
  --host H               server address (default 127.0.0.1)
  --port P               server port (required)
  --dataset NAME         dataset to open (default phantom)
  --token T              access token, if the server wants one
View:
  --direction X,Y,Z      start (and reset) viewing direction, patient LPS (default 0,1,0)
  --up X,Y,Z             start up vector (default 0,0,1)
  --levels J             Fourier-wavelet levels 0..12 (default 3; keys 0-4, L)
  --wavelet W            haar | spline2 | cdf97 (default haar)
  --kernel K             interpolation kernel (default: the dataset's)
  --zoom Z               start zoom, 1 = the volume fits the image (default 1)
Display:
  --width W, --height H  window size in screen pixels (default 800 x 840)
  --max-size M           largest image size requested (default 1024)
  --rate R               interacting requests per second while dragging (default 20)
  --invert               inverted grey (the paper's figures)
  --window W --level L   fixed start window/level (default: automatic)
  --hud-scale N          status bar font scale (default: 2 on wide windows, else 1)
  --save-prefix P        S saves <P>_r<request>_s<stage>.exr (default fwvr_view)
Unattended (smoke test):
  --screenshot PATH      after the exit stage of the first view, write the image
                         area as shown (grey 0..1; .exr, .pfm or .png) and exit
  --screenshot-window    capture the whole window, status bar included
  --exit-after-stage K   stage to wait for (default: the final stage)
  --timeout S            give up after S seconds, exit 1 (default 60)
  --help                 this text
Keys: drag left = rotate, drag right = window/level, wheel or +/- = zoom,
  [ ] window, ; ' level, A auto window, I invert, 0-4/L levels, arrows = turn 15
  degrees, R reset, S save stage, Q/Esc quit. See docs/viewer.md.
)";
}

int run(int argc, char** argv) {
  ArgParser args(argc, argv, {"help", "invert", "screenshot-window"});
  if (args.has("help")) {
    print_help();
    return 0;
  }
  StreamSourceOptions link;
  link.host = args.text("host", "127.0.0.1");
  link.port = args.integer("port", 0, 1, 65535);
  link.dataset = args.text("dataset", "phantom");
  link.token = args.text("token", "");

  ViewerOptions o;
  if (auto d = args.text("direction")) o.view.orientation.direction = parse_vec3(*d, "--direction");
  if (auto u = args.text("up")) o.view.orientation.up = parse_vec3(*u, "--up");
  o.view.orientation = orthonormalise(o.view.orientation);
  o.view.home = o.view.orientation;
  o.view.levels = args.integer("levels", 3, 0, 12);
  o.view.wavelet = parse_wavelet(args.text("wavelet", wavelet_name(kDefaultWavelet)));
  o.view.kernel = args.text("kernel", "");
  o.view.zoom = args.number("zoom", 1, kMinZoom, kMaxZoom);
  o.window_width = args.integer("width", o.window_width, 64, 16384);
  o.window_height = args.integer("height", o.window_height, 64, 16384);
  o.max_image_size = args.integer("max-size", o.max_image_size, 16, 16384);
  o.max_requests_per_second = args.number("rate", o.max_requests_per_second, 0.1, 1000);
  o.invert = args.has("invert");
  const bool has_window = args.has("window"), has_level = args.has("level");
  require(has_window == has_level, "--window and --level go together");
  if (has_window)
    o.window_level = WindowLevel{args.number("level", 0, -1e30, 1e30),
                                 args.number("window", 1, kMinWindow, kMaxWindow), o.invert};
  o.hud_scale = args.integer("hud-scale", o.hud_scale, 0, 8);
  o.save_prefix = args.text("save-prefix", o.save_prefix);
  o.screenshot = args.text("screenshot", "");
  o.screenshot_window = args.has("screenshot-window");
  o.exit_after_stage = args.integer("exit-after-stage", -1, -1, 64);
  o.timeout_s = args.number("timeout", o.timeout_s, 0.1, 86400);
  args.reject_unknown();
  require(link.port > 0, "--port P is required (see --help)");
  require(!o.screenshot_window || !o.screenshot.empty(), "--screenshot-window needs --screenshot PATH");

  // The first viewport is the window's image area; the viewer updates it with
  // every request.
  link.viewport_width = o.window_width;
  link.viewport_height = o.window_height;
  StreamViewSource source(link);
  return run_viewer(o, source);
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-viewer", run, argc, argv); }
