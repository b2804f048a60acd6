// View settings: image size from the window, pixel size from zoom, level
// limits.

#include <catch2/catch.hpp>

#include "client/viewer/view_settings.h"

using namespace fwvr;

TEST_CASE("image size follows the shorter side of the image area", "[viewer]") {
  CHECK(image_size_for_area(640, 462, 8, 0) == 456);
  CHECK(image_size_for_area(300, 900, 16, 0) == 288);
  CHECK(image_size_for_area(2000, 2000, 8, 1024) == 1024);
  CHECK(image_size_for_area(5, 5, 8, 0) == 8);   // never below one block
  CHECK(image_size_for_area(101, 101, 1, 0) == 100);  // always even
}

TEST_CASE("every image covers the volume, zoom asks for more pixels", "[viewer]") {
  const std::array<double, 3> spacing{0.5, 0.5, 1.25};
  const double extent = volume_extent({256, 256, 64}, spacing);
  CHECK(extent == 128);
  CHECK(finest_spacing(spacing) == 0.5);
  // Zoom 1 on a 256 x 300 area: M = 256, s = 0.5, shown 1:1.
  ImagePlan p = plan_image(256, 300, 16, 0, extent, 0.5, 1);
  CHECK(p.size == 256);
  CHECK(p.pixel_size * p.size == Approx(extent));
  CHECK(display_size_for(p.size, p.pixel_size, 256, extent / 1) == 256);
  // Zoom 1/2: half the pixels, twice the pixel size, shown at 128.
  p = plan_image(256, 300, 16, 0, extent, 0.5, 0.5);
  CHECK(p.size == 128);
  CHECK(p.pixel_size == 1);
  CHECK(display_size_for(p.size, p.pixel_size, 256, extent / 0.5) == 128);
  // Zoom 2 would need s = 0.25, finer than the voxels: s stays 0.5, M 256,
  // the display magnifies to 512 and crops.
  p = plan_image(256, 300, 16, 0, extent, 0.5, 2);
  CHECK(p.size == 256);
  CHECK(p.pixel_size == 0.5);
  CHECK(display_size_for(p.size, p.pixel_size, 256, extent / 2) == 512);
  // The maximum size caps M the same way.
  CHECK(plan_image(2000, 2000, 16, 1024, 4096, 1, 1).size == 1024);
  // Unknown extent: the area's size and the server's fit.
  p = plan_image(256, 256, 16, 0, 0, 1, 1);
  CHECK(p.size == 256);
  CHECK(p.pixel_size == 0);
  CHECK(zoom_by(1, 4) == Approx(2));
  CHECK(zoom_by(1, -8) == Approx(0.25));
  CHECK(zoom_by(1, 1000) == kMaxZoom);
  CHECK(zoom_by(1, -1000) == kMinZoom);
}

TEST_CASE("a small volume in a large window is magnified, not oversampled", "[viewer]") {
  // 64^3 phantom, unit spacing, 800 x 796 area, J = 3 (multiple 16).
  const ImagePlan p = plan_image(800, 796, 16, 1024, 64, 1, 1);
  CHECK(p.pixel_size == 1);
  CHECK(p.size == 64);
  const int area = image_size_for_area(800, 796, 16, 1024);
  CHECK(area == 784);
  CHECK(display_size_for(p.size, p.pixel_size, area, 64) == 784);
  // Unknown field of view: as is.
  CHECK(display_size_for(96, 1, 256, 0) == 96);
}

TEST_CASE("levels are limited by the wavelet and the server", "[viewer]") {
  CHECK(allowed_levels(4, 3, 0) == 3);
  CHECK(allowed_levels(4, 6, 2) == 2);
  CHECK(allowed_levels(2, 6, 8) == 2);
  CHECK(allowed_levels(3, -1, 8) == 0);
}

TEST_CASE("the level keys cycle through 1..4 and never offer plain FVR", "[viewer]") {
  CHECK(cycle_levels(3, 1, 4) == 4);
  CHECK(cycle_levels(4, 1, 4) == 1);
  CHECK(cycle_levels(1, -1, 4) == 4);
  CHECK(cycle_levels(2, -1, 4) == 1);
  CHECK(cycle_levels(0, 1, 4) == 2);  // a start value of 0 is lifted to 1 first
  for (int j = -2; j <= 6; ++j)
    for (int step : {-1, 1}) {
      const int next = cycle_levels(j, step, 4);
      CHECK(next >= 1);
      CHECK(next <= 4);
    }
}

TEST_CASE("R resets orientation, zoom and level to the start view, keeping wavelet and kernel", "[viewer]") {
  fwvr::ViewSettings start;
  start.orientation = {{0, 1, 0}, {0, 0, 1}};
  start.home = start.orientation;
  start.levels = 3;
  fwvr::ViewSettings now = start;
  now.orientation = {{1, 0, 0}, {0, 1, 0}};  // dragged
  now.zoom = fwvr::zoom_by(1, 5);
  now.levels = 1;                            // the level keys, or a J the server cut
  now.wavelet = fwvr::Wavelet::kCdf97;
  now.kernel = "kb6";
  const fwvr::ViewSettings r = fwvr::reset_view(now, start);
  CHECK(r.orientation.direction.y == 1);
  CHECK(r.orientation.up.z == 1);
  CHECK(r.zoom == 1);
  CHECK(r.levels == 3);
  CHECK(r.wavelet == fwvr::Wavelet::kCdf97);
  CHECK(r.kernel == "kb6");
}
