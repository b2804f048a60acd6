#pragma once
// GlDisplay: draws the current stage and the status bar with OpenGL 3.3 core
// (llvmpipe under Xvfb provides it; GLFW makes the context). The stage is a
// GL_R32F texture holding the float pixel values unchanged; the fragment
// shader applies window/level (window_level.h) so that changing the window
// costs no upload. At 1:1 the image is drawn one texel per framebuffer pixel
// (GL_NEAREST, integer offsets), so a read-back of that area is the
// displayed picture exactly; magnified (view_settings.h) it is filtered
// linearly. Needs the GL context current on the calling thread for its whole
// life.

#include <cstdint>
#include <vector>

#include "client/viewer/hud.h"
#include "client/viewer/window_level.h"
#include "common/image.h"

namespace fwvr {

// Framebuffer layout, in framebuffer pixels with y up (GL convention): the
// status bar is the bottom `hud_height` rows, the image area everything above.
struct DisplayLayout {
  int framebuffer_width = 0;
  int framebuffer_height = 0;
  int hud_height = 0;
  int display_size = 0;  // pixels the image covers (M: 1:1, more: magnified)
  int image_x = 0;       // lower-left corner of the image
  int image_y = 0;

  int area_width() const { return framebuffer_width; }
  int area_height() const { return framebuffer_height - hud_height; }
};

// The image shown at display_size x display_size pixels, centred in the
// image area (clipped at its edges when the window shrank since the request).
DisplayLayout make_layout(int framebuffer_width, int framebuffer_height, int hud_height, int display_size);

class GlDisplay {
 public:
  GlDisplay();  // compiles the shaders; throws fwvr::Error with the GL log on failure
  ~GlDisplay();
  GlDisplay(const GlDisplay&) = delete;
  GlDisplay& operator=(const GlDisplay&) = delete;

  void set_image(const Image& image);
  void set_hud(const HudBitmap& hud);
  int image_size() const { return image_size_; }

  // Clears and draws image and status bar into the back buffer.
  void draw(const DisplayLayout& layout, const WindowLevel& window_level);
  // Grey bytes (the red channel) of a w x h block of the back buffer at (x, y),
  // row 0 = top row of the block. Call after draw(), before swapping.
  std::vector<uint8_t> read_pixels(int x, int y, int width, int height) const;

 private:
  unsigned image_program_ = 0, hud_program_ = 0;
  unsigned vertex_array_ = 0;
  unsigned image_texture_ = 0, hud_texture_ = 0;
  int image_size_ = 0;
  int hud_width_ = 0, hud_height_ = 0;
  int image_low_ = -1, image_width_ = -1, image_invert_ = -1;  // uniform locations
};

}  // namespace fwvr
