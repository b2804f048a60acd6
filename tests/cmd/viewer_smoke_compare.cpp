// fwvr-viewer-compare: the check of the viewer's smoke test. Compares a
// screenshot of the viewer's image area (display grey in [0, 1], as written
// by fwvr-viewer --screenshot) with the headless client's float image of the
// same view put through the same window/level map (window_level.h), in 8-bit
// display levels. Exit 0 when within tolerance, 1 when not, 2 on bad input.
//
// Tolerance: the shader evaluates g = (x - low) / width in 32-bit float and
// the framebuffer rounds 255 g to the nearest byte; the reference does the
// same in double. Where 255 g lies within float rounding of a .5 boundary the
// two may differ by one level, never more; the headless client and the viewer
// decode the same bands with the same code, so the float images agree to
// rounding too. Default: at most 1 level anywhere, and at most 1% of the
// pixels off by that level.

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "client/viewer/window_level.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/image_io.h"

namespace {

using namespace fwvr;

int run(int argc, char** argv) {
  std::string shot_path, ref_path;
  double window = 1, level = 0, max_fraction = 0.01;
  bool invert = false;
  int max_levels = 1;
  CLI::App app{"fwvr-viewer-compare: the viewer's screenshot against the headless client's image.",
               "fwvr-viewer-compare"};
  setup_app(app);
  app.add_option("screenshot", shot_path, "fwvr-viewer --screenshot output")->required();
  app.add_option("reference", ref_path, "The headless client's float image")->required();
  auto* w = app.add_option("--window", window, "Window")->check(kFinite)->check(CLI::Range(1e-30, 1e30));
  auto* l = app.add_option("--level", level, "Level")->check(kFinite);
  w->needs(l);
  l->needs(w);
  app.add_flag("--invert", invert, "Inverted grey");
  app.add_option("--max-levels", max_levels, "Largest difference in display levels")->check(CLI::Range(0, 255));
  app.add_option("--max-fraction", max_fraction, "Largest fraction of pixels that differ")
      ->check(kFinite)->check(CLI::Range(0.0, 1.0));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  const bool has_window = app.count("--window") > 0;

  const Image shot = read_image(shot_path);
  const Image ref = read_image(ref_path);
  require(shot.width == ref.width && shot.height == ref.height,
          "screenshot is " + std::to_string(shot.width) + "x" + std::to_string(shot.height) +
              ", reference " + std::to_string(ref.width) + "x" + std::to_string(ref.height));
  WindowLevel wl = has_window ? WindowLevel{level, window, invert} : auto_window_level(ref, invert);

  long long off = 0, worst = 0;
  double sum = 0;
  for (size_t i = 0; i < ref.pixels.size(); ++i) {
    const long long shown = std::lround(255.0 * shot.pixels[i]);
    const long long expected = display_byte(wl, ref.pixels[i]);
    const long long d = std::llabs(shown - expected);
    worst = std::max(worst, d);
    off += d > 0;
    sum += static_cast<double>(d);
  }
  const double fraction = static_cast<double>(off) / static_cast<double>(ref.pixels.size());
  std::printf("compare %dx%d window %.9g level %.9g: max %lld levels, %lld pixels differ (%.4f%%), "
              "mean %.5f levels\n",
              ref.width, ref.height, wl.window, wl.level, worst, off, 100 * fraction,
              sum / static_cast<double>(ref.pixels.size()));
  return worst <= max_levels && fraction <= max_fraction ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-viewer-compare", run, argc, argv); }
