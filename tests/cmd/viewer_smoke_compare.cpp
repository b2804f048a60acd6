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
  ArgParser args(argc, argv, {"invert", "help"});
  if (args.has("help")) {
    std::puts("fwvr-viewer-compare SCREENSHOT REFERENCE [--window W --level L] [--invert]\n"
              "    [--max-levels N (default 1)] [--max-fraction F (default 0.01)]");
    return 0;
  }
  const bool has_window = args.has("window"), has_level = args.has("level");
  const double window = args.number("window", 1, 1e-30, 1e30);
  const double level = args.number("level", 0, -1e30, 1e30);
  const bool invert = args.has("invert");
  const int max_levels = args.integer("max-levels", 1, 0, 255);
  const double max_fraction = args.number("max-fraction", 0.01, 0, 1);
  args.reject_unknown(2);
  require(args.positional().size() == 2, "expected SCREENSHOT and REFERENCE (see --help)");
  require(has_window == has_level, "--window and --level go together");

  const Image shot = read_image(args.positional()[0]);
  const Image ref = read_image(args.positional()[1]);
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

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const fwvr::Error& e) {
    std::fprintf(stderr, "fwvr-viewer-compare: %s\n", e.what());
    return 2;
  }
}
