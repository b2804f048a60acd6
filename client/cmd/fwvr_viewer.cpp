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

void add_options(CLI::App& app, StreamSourceOptions& link, ViewerOptions& o, Vec3& direction, Vec3& up,
                 double& window, double& level, std::string& wavelet) {
  const std::string conn = "Connection";
  app.add_option("--host", link.host, "Server address")->group(conn);
  app.add_option("--port", link.port, "Server port")->check(CLI::Range(1, 65535))->required()->group(conn);
  app.add_option("--dataset", link.dataset, "Dataset to open")->type_name("NAME")->group(conn);
  app.add_option("--token", link.token, "Access token, if the server wants one")->group(conn);
  add_tls_client_options(app, link.tls, conn);
  app.add_option("--retries", link.retries,
                 "When the connection fails or the server is busy or stopping (not when it refuses the "
                 "request): connect again after 50 ms doubling to 2 s (jittered), open the dataset and ask for "
                 "the view again, up to N times per view, the first connection included (as fwvr-client)")
      ->type_name("N")->check(CLI::Range(0, 1000))->group(conn);

  const std::string view = "View";
  add_vec3_option(app, "--direction", direction, "Start (and reset) viewing direction, patient LPS")->group(view);
  add_vec3_option(app, "--up", up, "Start up vector")->group(view);
  app.add_option("--levels", o.view.levels, "Fourier-wavelet levels J (keys 1-4, L)")
      ->check(CLI::Range(0, 12))->group(view);
  app.add_option("--wavelet", wavelet, "Wavelet: " + join_names(wavelet_names()))
      ->check(checked_by([](const std::string& t) { parse_wavelet(t); }, ""))->group(view);
  app.add_option("--kernel", o.view.kernel, "Interpolation kernel (default: the dataset's)")->group(view);
  app.add_option("--tolerance", o.view.tolerance,
                 "NRMSE of the interpolation every view must meet, in (0, 1); the server refuses it, naming what the "
                 "dataset reaches, when its spectrum cannot (docs/method.md section 6)")
      ->type_name("EPS")->check(kFinite)->check(CLI::Range(1e-12, 0.999999))->default_str("none")->group(view);
  app.add_option("--zoom", o.view.zoom, "Start zoom, 1 = the volume fits the image")
      ->check(kFinite)->check(CLI::Range(kMinZoom, kMaxZoom))->group(view);

  const std::string display = "Display";
  app.add_option("--width", o.window_width, "Window width in screen pixels")
      ->check(CLI::Range(64, 16384))->group(display);
  app.add_option("--height", o.window_height, "Window height in screen pixels")
      ->check(CLI::Range(64, 16384))->group(display);
  app.add_option("--max-size", o.max_image_size, "Largest image size requested")
      ->check(CLI::Range(16, 16384))->group(display);
  app.add_option("--rate", o.max_requests_per_second, "Interacting requests per second while dragging")
      ->check(kFinite)->check(CLI::Range(0.1, 1000.0))->group(display);
  app.add_flag("--invert", o.invert, "Inverted grey (the paper's figures)")->group(display);
  auto* w = app.add_option("--window", window, "Fixed start window (with --level; default: automatic)")
                ->type_name("W")->check(kFinite)->check(CLI::Range(kMinWindow, kMaxWindow))->default_str("")
                ->group(display);
  auto* l = app.add_option("--level", level, "Fixed start level (with --window)")
                ->type_name("L")->check(kFinite)->default_str("")->group(display);
  w->needs(l);
  l->needs(w);
  app.add_option("--hud-scale", o.hud_scale, "Status bar font scale (0: 2 on wide windows, else 1)")
      ->check(CLI::Range(0, 8))->group(display);
  app.add_option("--save-prefix", o.save_prefix, "S saves <P>_r<request>_s<stage>.exr, stage 0 = the approximation")
      ->type_name("P")->group(display);

  const std::string unattended = "Unattended (smoke test)";
  auto* shot = app.add_option("--screenshot", o.screenshot,
                              "After the exit stage of the first view, write the image area as shown (grey "
                              "0..1; .exr, .pfm or .png) and exit")
                   ->type_name("PATH")->group(unattended);
  app.add_flag("--screenshot-window", o.screenshot_window, "Capture the whole window, status bar included")
      ->needs(shot)->group(unattended);
  app.add_option("--exit-after-stage", o.exit_after_stage, "Stage to wait for (-1: the final stage)")
      ->type_name("K")->check(CLI::Range(-1, 64))->group(unattended);
  app.add_option("--timeout", o.timeout_s, "Give up after S seconds, exit 1")
      ->type_name("S")->check(kFinite)->check(CLI::Range(0.1, 86400.0))->group(unattended);
  app.footer(
      "Keys: drag left = rotate, drag right = window/level, wheel or +/- = zoom,\n"
      "  [ ] window, ; ' level, A auto window, I invert, 1-4/L levels, arrows = turn 15\n"
      "  degrees, R reset, S save stage, Q/Esc quit. See docs/viewer.md.\n");
}

int run(int argc, char** argv) {
  StreamSourceOptions link;
  ViewerOptions o;
  Vec3 direction = o.view.orientation.direction, up = o.view.orientation.up;
  double window = 1, level = 0;
  std::string wavelet = wavelet_name(kDefaultWavelet);
  CLI::App app{"fwvr-viewer: interactive, progressive X-ray views from an fwvr-server.", "fwvr-viewer"};
  setup_app(app);
  add_options(app, link, o, direction, up, window, level, wavelet);
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  o.view.wavelet = parse_wavelet(wavelet);
  o.view.orientation.direction = direction;
  o.view.orientation.up = up;
  o.view.orientation = orthonormalise(o.view.orientation);
  o.view.home = o.view.orientation;
  if (app.count("--window")) o.window_level = WindowLevel{level, window, o.invert};

  // The first viewport is the window's image area; the viewer updates it with
  // every request.
  link.viewport_width = o.window_width;
  link.viewport_height = o.window_height;
  StreamViewSource source(link);
  return run_viewer(o, source);
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-viewer", run, argc, argv); }
