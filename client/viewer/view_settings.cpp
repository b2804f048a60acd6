#include "client/viewer/view_settings.h"

#include <algorithm>
#include <cmath>

namespace fwvr {

double zoom_by(double zoom, int steps) {
  return std::clamp(zoom * std::pow(kZoomStep, steps), kMinZoom, kMaxZoom);
}

int image_size_for_area(int width, int height, int multiple, int max_size) {
  multiple = std::max(2, multiple + (multiple & 1));
  int side = std::min(width, height);
  if (max_size > 0) side = std::min(side, max_size);
  return std::max(multiple, side / multiple * multiple);
}

ImagePlan plan_image(int area_width, int area_height, int multiple, int max_size, double extent,
                     double finest, double zoom) {
  ImagePlan plan;
  const int area = image_size_for_area(area_width, area_height, multiple, max_size);
  if (!(extent > 0) || !(zoom > 0)) {
    plan.size = area;  // server's fit
    return plan;
  }
  double target = std::min(area * zoom, 1e6);
  if (finest > 0) target = std::min(target, extent / finest + 1e-9);
  const int side = static_cast<int>(std::floor(target));
  plan.size = image_size_for_area(side, side, multiple, max_size);
  plan.pixel_size = extent / plan.size;
  return plan;
}

int display_size_for(int size, double pixel_size, int area_size, double fov) {
  if (!(fov > 0) || !(pixel_size > 0)) return size;
  return static_cast<int>(std::lround(size * pixel_size * area_size / fov));
}

int allowed_levels(int wanted, int wavelet_max_levels, int server_max) {
  int j = std::min(wanted, wavelet_max_levels);
  if (server_max > 0) j = std::min(j, server_max);
  return std::max(j, 0);
}

int cycle_levels(int levels, int step, int max_levels) {
  const int j = std::clamp(levels, 1, max_levels) - 1 + step % max_levels + max_levels;
  return j % max_levels + 1;
}

ViewSettings reset_view(const ViewSettings& current, const ViewSettings& start) {
  ViewSettings r = current;
  r.orientation = start.home;
  r.home = start.home;
  r.zoom = start.zoom;
  r.levels = start.levels;
  return r;
}

}  // namespace fwvr
