#pragma once
// Image: a single-channel float picture, row-major, row 0 at the top (the
// geometry convention's v axis points down the rows). Pixel values are line
// integrals (density x world length).

#include <cstddef>
#include <vector>

namespace fwvr {

struct Image {
  int width = 0;   // columns (u axis)
  int height = 0;  // rows (v axis)
  std::vector<float> pixels;

  Image() = default;
  Image(int w, int h) : width(w), height(h), pixels(static_cast<size_t>(w) * h, 0.f) {}
  float& at(int c, int r) { return pixels[static_cast<size_t>(r) * width + c]; }
  float at(int c, int r) const { return pixels[static_cast<size_t>(r) * width + c]; }
};

}  // namespace fwvr
