#include "client/viewer/gl_display.h"

#define GLFW_INCLUDE_GLCOREARB
#define GL_GLEXT_PROTOTYPES  // GLVND's libOpenGL exports the core 3.3 entry points
#include <GLFW/glfw3.h>

#include <algorithm>
#include <string>

#include "common/error.h"

namespace fwvr {
namespace {

// One quad from gl_VertexID (triangle strip of 4), no vertex buffer. uv has
// v = 0 at the top edge so that texture row 0 (image row 0) is drawn on top.
constexpr const char* kVertexShader = R"(#version 330 core
out vec2 uv;
void main() {
  vec2 p = vec2(float(gl_VertexID & 1), float(gl_VertexID >> 1)) * 2.0 - 1.0;
  uv = vec2(0.5 + 0.5 * p.x, 0.5 - 0.5 * p.y);
  gl_Position = vec4(p, 0.0, 1.0);
}
)";

// window_level.h: g = clamp((x - low) / width, 0, 1), inverted 1 - g.
constexpr const char* kImageShader = R"(#version 330 core
in vec2 uv;
out vec4 colour;
uniform sampler2D image;
uniform float low;
uniform float width;
uniform int invert;
void main() {
  float g = clamp((texture(image, uv).r - low) / width, 0.0, 1.0);
  if (invert != 0) g = 1.0 - g;
  colour = vec4(g, g, g, 1.0);
}
)";

constexpr const char* kHudShader = R"(#version 330 core
in vec2 uv;
out vec4 colour;
uniform sampler2D text;
void main() {
  float ink = texture(text, uv).r;
  colour = vec4(mix(vec3(0.08, 0.09, 0.11), vec3(1.0, 0.86, 0.35), ink), 1.0);
}
)";

GLuint compile(GLenum kind, const char* source) {
  const GLuint shader = glCreateShader(kind);
  glShaderSource(shader, 1, &source, nullptr);
  glCompileShader(shader);
  GLint ok = 0;
  glGetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048] = {};
    glGetShaderInfoLog(shader, sizeof log, nullptr, log);
    glDeleteShader(shader);
    throw Error(std::string("GL shader compilation failed: ") + log);
  }
  return shader;
}

GLuint link_program(const char* fragment) {
  const GLuint vs = compile(GL_VERTEX_SHADER, kVertexShader);
  const GLuint fs = compile(GL_FRAGMENT_SHADER, fragment);
  const GLuint program = glCreateProgram();
  glAttachShader(program, vs);
  glAttachShader(program, fs);
  glLinkProgram(program);
  glDeleteShader(vs);
  glDeleteShader(fs);
  GLint ok = 0;
  glGetProgramiv(program, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[2048] = {};
    glGetProgramInfoLog(program, sizeof log, nullptr, log);
    glDeleteProgram(program);
    throw Error(std::string("GL program link failed: ") + log);
  }
  return program;
}

GLuint make_texture() {
  GLuint t = 0;
  glGenTextures(1, &t);
  glBindTexture(GL_TEXTURE_2D, t);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
  return t;
}

}  // namespace

DisplayLayout make_layout(int framebuffer_width, int framebuffer_height, int hud_height, int display_size) {
  DisplayLayout l;
  l.framebuffer_width = framebuffer_width;
  l.framebuffer_height = framebuffer_height;
  l.hud_height = std::clamp(hud_height, 0, std::max(framebuffer_height, 0));
  l.display_size = display_size;
  // Integer offsets keep texel centres on pixel centres.
  l.image_x = (l.area_width() - display_size) / 2;
  l.image_y = l.hud_height + (l.area_height() - display_size) / 2;
  return l;
}

GlDisplay::GlDisplay() {
  image_program_ = link_program(kImageShader);
  hud_program_ = link_program(kHudShader);
  image_low_ = glGetUniformLocation(image_program_, "low");
  image_width_ = glGetUniformLocation(image_program_, "width");
  image_invert_ = glGetUniformLocation(image_program_, "invert");
  glUseProgram(image_program_);
  glUniform1i(glGetUniformLocation(image_program_, "image"), 0);
  glUseProgram(hud_program_);
  glUniform1i(glGetUniformLocation(hud_program_, "text"), 0);
  glUseProgram(0);
  glGenVertexArrays(1, &vertex_array_);  // core profile draws need one bound
  image_texture_ = make_texture();
  hud_texture_ = make_texture();
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
}

GlDisplay::~GlDisplay() {
  glDeleteTextures(1, &image_texture_);
  glDeleteTextures(1, &hud_texture_);
  glDeleteVertexArrays(1, &vertex_array_);
  glDeleteProgram(image_program_);
  glDeleteProgram(hud_program_);
}

void GlDisplay::set_image(const Image& image) {
  glBindTexture(GL_TEXTURE_2D, image_texture_);
  glTexImage2D(GL_TEXTURE_2D, 0, GL_R32F, image.width, image.height, 0, GL_RED, GL_FLOAT,
               image.pixels.data());
  image_size_ = image.width;
}

void GlDisplay::set_hud(const HudBitmap& hud) {
  glBindTexture(GL_TEXTURE_2D, hud_texture_);
  glTexImage2D(GL_TEXTURE_2D, 0, GL_R8, hud.width, hud.height, 0, GL_RED, GL_UNSIGNED_BYTE,
               hud.coverage.data());
  hud_width_ = hud.width;
  hud_height_ = hud.height;
}

void GlDisplay::draw(const DisplayLayout& layout, const WindowLevel& wl) {
  glViewport(0, 0, layout.framebuffer_width, layout.framebuffer_height);
  glClearColor(0.18f, 0.18f, 0.2f, 1.f);
  glClear(GL_COLOR_BUFFER_BIT);
  glBindVertexArray(vertex_array_);
  glActiveTexture(GL_TEXTURE0);
  if (image_size_ > 0 && layout.display_size > 0) {
    // A zoomed image is larger than the area: the scissor crops it there.
    glEnable(GL_SCISSOR_TEST);
    glScissor(0, layout.hud_height, layout.area_width(), layout.area_height());
    glViewport(layout.image_x, layout.image_y, layout.display_size, layout.display_size);
    glBindTexture(GL_TEXTURE_2D, image_texture_);
    const GLint filter = layout.display_size == image_size_ ? GL_NEAREST : GL_LINEAR;
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, filter);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, filter);
    glUseProgram(image_program_);
    glUniform1f(image_low_, static_cast<float>(wl.low()));
    glUniform1f(image_width_, static_cast<float>(wl.window));
    glUniform1i(image_invert_, wl.invert ? 1 : 0);
    glDrawArrays(GL_TRIANGLE_STRIP, 0, 4);
    glDisable(GL_SCISSOR_TEST);
  }
  if (hud_width_ > 0 && hud_height_ > 0) {
    glViewport(0, 0, hud_width_, hud_height_);
    glUseProgram(hud_program_);
    glBindTexture(GL_TEXTURE_2D, hud_texture_);
    glDrawArrays(GL_TRIANGLE_STRIP, 0, 4);
  }
  glUseProgram(0);
  glBindVertexArray(0);
}

std::vector<uint8_t> GlDisplay::read_pixels(int x, int y, int width, int height) const {
  std::vector<uint8_t> bottom_up(static_cast<size_t>(width) * height);
  glReadBuffer(GL_BACK);
  glReadPixels(x, y, width, height, GL_RED, GL_UNSIGNED_BYTE, bottom_up.data());
  std::vector<uint8_t> rows(bottom_up.size());
  for (int r = 0; r < height; ++r)
    std::copy_n(bottom_up.begin() + static_cast<ptrdiff_t>(height - 1 - r) * width, width,
                rows.begin() + static_cast<ptrdiff_t>(r) * width);
  return rows;
}

}  // namespace fwvr
