#include "client/viewer/viewer_app.h"

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>

#include "client/viewer/bitmap_font.h"
#include "client/viewer/gl_display.h"
#include "client/viewer/hud.h"
#include "client/viewer/request_throttle.h"
#include "common/error.h"
#include "common/image_io.h"
#include "common/wavelet_filters.h"
#include "common/timing.h"

namespace fwvr {
namespace {

constexpr double kArrowStepRadians = M_PI / 12;  // 15 degrees per arrow key
constexpr int kMaxLevelsKey = 4;
constexpr double kStallMs = 2000;

bool ends_with_png(const std::string& path) {
  if (path.size() < 4) return false;
  std::string ext = path.substr(path.size() - 4);
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext == ".png";
}

// RAII for glfwInit/glfwTerminate and the window.
struct GlfwSession {
  GlfwSession() {
    glfwSetErrorCallback([](int, const char* text) { std::fprintf(stderr, "fwvr-viewer: GLFW: %s\n", text); });
    require(glfwInit() == GLFW_TRUE, "cannot initialise GLFW (is DISPLAY set?)");
  }
  ~GlfwSession() { glfwTerminate(); }
  GlfwSession(const GlfwSession&) = delete;
  GlfwSession& operator=(const GlfwSession&) = delete;
};

struct WindowDeleter {
  void operator()(GLFWwindow* w) const { glfwDestroyWindow(w); }
};

class Viewer {
 public:
  Viewer(const ViewerOptions& options, ViewSource& source, GLFWwindow* window)
      : options_(options),
        source_(source),
        window_(window),
        settings_(options.view),
        throttle_(1000.0 / effective_rate(options, source.info())),
        start_(std::chrono::steady_clock::now()),
        display_(std::make_unique<GlDisplay>()) {
    wl_ = options.window_level.value_or(WindowLevel{});
    wl_.invert = options.invert;
    auto_window_ = !options.window_level.has_value();
    status_.link = source.info().server + " " + source.info().dataset;
    status_.connected = true;
    glfwSetWindowUserPointer(window_, this);
    glfwSetKeyCallback(window_, [](GLFWwindow* w, int key, int, int action, int mods) {
      self(w)->on_key(key, action, mods);
    });
    glfwSetCharCallback(window_, [](GLFWwindow* w, unsigned int c) { self(w)->on_char(c); });
    glfwSetMouseButtonCallback(window_, [](GLFWwindow* w, int button, int action, int) {
      self(w)->on_button(button, action);
    });
    glfwSetCursorPosCallback(window_, [](GLFWwindow* w, double x, double y) { self(w)->on_cursor(x, y); });
    glfwSetScrollCallback(window_, [](GLFWwindow* w, double, double dy) {
      self(w)->zoom(dy > 0 ? 1 : (dy < 0 ? -1 : 0));
    });
    glfwSetFramebufferSizeCallback(window_, [](GLFWwindow* w, int, int) { self(w)->on_resize(); });
  }

  int run() {
    settled_pending_ = true;
    while (!glfwWindowShouldClose(window_)) {
      // Receive first: a stage that has just arrived is shown, and frees the
      // interacting slot, before the next request is considered.
      receive();
      const double now = now_ms();
      send_requests(now);
      if (const std::optional<int> code = unattended_exit(now)) return *code;
      if (dirty_) draw();
      glfwWaitEventsTimeout(wait_seconds(now_ms()));
    }
    return 0;
  }

 private:
  static Viewer* self(GLFWwindow* w) { return static_cast<Viewer*>(glfwGetWindowUserPointer(w)); }

  static double effective_rate(const ViewerOptions& o, const SourceInfo& info) {
    double rate = o.max_requests_per_second > 0 ? o.max_requests_per_second : 20;
    if (info.max_requests_per_second > 0) rate = std::min(rate, info.max_requests_per_second);
    return rate;
  }

  bool unattended() const { return !options_.screenshot.empty(); }

  // The unattended mode (--screenshot, the smoke test): the exit code once it
  // has taken its screenshot, timed out or lost the link; nothing while it
  // waits (or when a user is at the window).
  std::optional<int> unattended_exit(double now) {
    if (!unattended()) return std::nullopt;
    if (screenshot_due_) return finish_unattended();
    if (now > options_.timeout_s * 1000) {
      std::fprintf(stderr, "fwvr-viewer: no stage %d of the first view after %.0f s\n", options_.exit_after_stage,
                   options_.timeout_s);
      return 1;
    }
    if (link_lost_) return 1;
    return std::nullopt;
  }

  // Font scale of the status bar: the option, or 2 on windows wide enough for
  // the longest line at scale 2 (about 60 characters), else 1.
  int hud_scale(int framebuffer_width) const {
    if (options_.hud_scale > 0) return options_.hud_scale;
    return framebuffer_width >= 2 * (60 * kCellWidth + 2 * kHudMargin) ? 2 : 1;
  }

  double now_ms() const {
    return ms_since(start_);
  }

  // Framebuffer geometry. Mouse positions come in screen coordinates; the
  // ratio converts them (they differ on HiDPI displays).
  struct Frame {
    int width, height, hud;
    double scale_x, scale_y;
    int area_width() const { return width; }
    int area_height() const { return std::max(height - hud, 1); }
  };
  Frame frame() const {
    Frame f{};
    glfwGetFramebufferSize(window_, &f.width, &f.height);
    int ww = 1, wh = 1;
    glfwGetWindowSize(window_, &ww, &wh);
    f.scale_x = ww > 0 ? static_cast<double>(f.width) / ww : 1;
    f.scale_y = wh > 0 ? static_cast<double>(f.height) / wh : 1;
    f.hud = hud_height(kHudLines, hud_scale(f.width));
    return f;
  }

  int max_size() const {
    const int server = source_.info().max_image_size;
    const int own = options_.max_image_size;
    return server > 0 ? (own > 0 ? std::min(own, server) : server) : own;
  }
  // 2^(J+1): keeps L_J = M / 2^J even.
  int size_multiple() const { return 2 << std::max(settings_.levels, 0); }
  double fov() const { return volume_extent(source_.info().dims, source_.info().spacing) / settings_.zoom; }
  // The 1:1 image size of the current area (view_settings.h).
  int area_image_size(const Frame& f) const {
    return image_size_for_area(f.area_width(), f.area_height(), size_multiple(), max_size());
  }

  // The request for the current settings and window.
  ViewParams params(bool interacting) const {
    const Frame f = frame();
    const SourceInfo& info = source_.info();
    const ImagePlan plan = plan_image(f.area_width(), f.area_height(), size_multiple(), max_size(),
                                      volume_extent(info.dims, info.spacing), finest_spacing(info.spacing),
                                      settings_.zoom);
    ViewParams p;
    p.direction = settings_.orientation.direction;
    p.up = settings_.orientation.up;
    p.size = plan.size;
    p.pixel = plan.pixel_size;
    p.fit = !(plan.pixel_size > 0);  // extent unknown: the server's fit
    p.levels = allowed_levels(settings_.levels, max_levels(settings_.wavelet, p.size), info.max_levels);
    p.wavelet = settings_.wavelet;
    p.kernel = settings_.kernel;
    p.tolerance = settings_.tolerance;
    p.interacting = interacting;
    p.viewport_width = f.area_width();
    p.viewport_height = f.area_height();
    // Coded views: an interacting request asks for one picture per 100 ms
    // (the drag's 10 Hz) and is pipelined (docs/protocol.md section 6.1):
    // it goes out once the previous picture's last bytes take about a round
    // trip (ViewSource::next_view_due) and queues behind them, its budget the
    // bytes of a whole interval at the measured rate. The settled one
    // supersedes and resumes the same stream.
    if (interacting) {
      p.frame_interval_ms = 100;
      p.pipelined = true;
    }
    return p;
  }

  DisplayLayout layout(const Frame& f) const {
    const int shown = display_->image_size();
    const int display = shown > 0 ? display_size_for(shown, current_.pixel_size, area_image_size(f), fov()) : 0;
    return make_layout(f.width, f.height, f.hud, display);
  }

  void send(bool interacting, double now) {
    if (link_lost_) return;
    try {
      const ViewParams p = params(interacting);
      newest_request_ = source_.request(p);
      status_.waiting = true;
      status_.size = p.size;
      status_.levels = p.levels;
      status_.wavelet = wavelet_name(p.wavelet);
      throttle_.sent(now);
      last_sent_ms_ = now;
      last_sent_interacting_ = interacting;
      dirty_ = true;
    } catch (const Error& e) {
      lose_link(e);
    }
  }

  void send_requests(double now) {
    // While dragging, one interacting request at a time (request_throttle.h),
    // the next one due shortly before the previous ends (pipelined).
    const bool previous_answered =
        interacting_request_may_go(last_sent_interacting_, !source_.next_view_due(), now, last_sent_ms_, kStallMs);
    if (drag_ && previous_answered && throttle_.take_due(now)) send(true, now);
    if (settled_pending_ && !drag_) {
      settled_pending_ = false;
      send(false, now);
    }
  }

  void receive() {
    if (link_lost_) return;
    SourceUpdate update;
    try {
      update = source_.poll();
    } catch (const Error& e) {
      lose_link(e);
      return;
    }
    for (const std::string& note : update.notes) {
      status_.note = note;
      std::fprintf(stderr, "fwvr-viewer: %s\n", note.c_str());
      dirty_ = true;
    }
    for (StageImage& s : update.stages) show(std::move(s));
    // A refused view delivers no final stage: the HUD stops waiting once
    // the source has nothing open, and the next request goes out as usual.
    if (status_.waiting && !source_.busy()) {
      status_.waiting = false;
      dirty_ = true;
    }
  }

  void show(StageImage&& s) {
    if (s.ticket < current_.ticket) return;  // older than what is on screen
    const StageStats& st = s.stats;
    if (auto_window_) {
      // Automatic window from the first stage, refined once on the first
      // final stage, then kept fixed so that refinement does not flicker.
      wl_ = auto_window_level(s.image, wl_.invert);
      if (st.final && !st.interacting) auto_window_ = false;
    }
    display_->set_image(s.image);
    status_.have_stage = true;
    status_.request_id = st.request_id;
    status_.stage = st.stage;
    status_.stages = st.stages;
    status_.level = st.level;
    status_.interacting = st.interacting;
    status_.complete = st.final;
    status_.bytes = st.bytes;
    status_.latency_ms = st.latency_ms;
    status_.reconstruct_ms = st.reconstruct_ms;
    status_.coded = st.coded;
    status_.psnr_db = st.psnr_db;
    status_.link_kbit_s = st.latency_ms > 0 ? st.bytes * 8.0 / st.latency_ms : 0;
    status_.size = s.size;
    status_.pixel_size = s.pixel_size;
    status_.levels = s.view.levels;
    status_.waiting = s.ticket != newest_request_ || !st.final;
    std::printf("%s\n", stage_line(status_).c_str());
    std::fflush(stdout);
    if (unattended() && (options_.exit_after_stage < 0 ? st.final : st.stage >= options_.exit_after_stage))
      screenshot_due_ = true;
    current_ = std::move(s);
    dirty_ = true;
  }

  void lose_link(const Error& e) {
    link_lost_ = true;
    status_.connected = false;
    status_.link = std::string("link lost: ") + e.what();
    std::fprintf(stderr, "fwvr-viewer: %s\n", e.what());
    dirty_ = true;
  }

  void draw() {
    const Frame f = frame();
    status_.window_level = wl_;
    display_->set_hud(render_text(hud_lines(status_), f.width, hud_scale(f.width)));
    display_->draw(layout(f), wl_);
    if (!unattended()) glfwSwapBuffers(window_);
    dirty_ = false;
  }

  int finish_unattended() {
    draw();  // the back buffer now holds the exit stage, not swapped
    const Frame f = frame();
    const DisplayLayout l = layout(f);
    require(options_.screenshot_window || l.display_size == current_.size,
            "the image is shown at " + std::to_string(l.display_size) + " pixels for " +
                std::to_string(current_.size) + " image pixels; a screenshot of the image needs 1:1 "
                "(an image area of M pixels with M x pixel size = the field of view)");
    int x = l.image_x, y = l.image_y, w = l.display_size, h = l.display_size;
    if (options_.screenshot_window) x = 0, y = 0, w = f.width, h = f.height;
    require(x >= 0 && y >= 0 && x + w <= f.width && y + h <= f.height,
            "the image does not fit the window; cannot take the screenshot");
    const std::vector<uint8_t> grey = display_->read_pixels(x, y, w, h);
    Image shot(w, h);
    for (size_t i = 0; i < grey.size(); ++i) shot.pixels[i] = grey[i] / 255.f;
    if (ends_with_png(options_.screenshot))
      write_image(options_.screenshot, shot, PngWindow{0.f, 1.f, false, 8});  // the bytes as shown, 8-bit
    else
      write_image(options_.screenshot, shot);
    // Everything the smoke test needs to ask the headless client for the same view.
    const ViewParams& o = current_.view;
    std::printf("screenshot %s %dx%d size %d pixel %.17g direction %.17g,%.17g,%.17g up %.17g,%.17g,%.17g "
                "window %.17g level %.17g%s\n",
                options_.screenshot.c_str(), w, h, current_.size, current_.pixel_size, o.direction.x,
                o.direction.y, o.direction.z, o.up.x, o.up.y, o.up.z, wl_.window, wl_.level,
                wl_.invert ? " inverted" : "");
    return 0;
  }

  double wait_seconds(double now) const {
    if (dirty_ || settled_pending_) return 0;
    double ms = source_.busy() ? 5 : 100;  // poll the link while bands come in
    const double due = throttle_.wait_ms(now);
    if (drag_ && due >= 0) ms = std::min(ms, due);
    return ms / 1000;
  }

  // ---- input

  // Cursor position in framebuffer pixels, y down from the top.
  void cursor(double& x, double& y) const {
    const Frame f = frame();
    glfwGetCursorPos(window_, &x, &y);
    x *= f.scale_x;
    y *= f.scale_y;
  }

  void on_button(int button, int action) {
    double x, y;
    cursor(x, y);
    const Frame f = frame();
    if (button == GLFW_MOUSE_BUTTON_LEFT) {
      if (action == GLFW_PRESS) {
        const double cx = f.area_width() / 2.0, cy = f.area_height() / 2.0;
        drag_.emplace(settings_.orientation, x, y, cx, cy, std::min(cx, cy));
      } else if (action == GLFW_RELEASE && drag_) {
        drag_.reset();
        throttle_.clear();
        settled_pending_ = true;  // the settled request: the picture refines
      }
    } else if (button == GLFW_MOUSE_BUTTON_RIGHT) {
      if (action == GLFW_PRESS) {
        wl_drag_ = true;
        wl_press_ = wl_;
        wl_x_ = x, wl_y_ = y;
        auto_window_ = false;
      } else if (action == GLFW_RELEASE) {
        wl_drag_ = false;
      }
    }
  }

  void on_cursor(double, double) {
    double x, y;
    cursor(x, y);
    if (drag_) {
      settings_.orientation = drag_->at(x, y);
      throttle_.change();
    }
    if (wl_drag_) {
      const bool invert = wl_.invert;
      wl_ = drag_window_level(wl_press_, x - wl_x_, y - wl_y_, frame().area_height());
      wl_.invert = invert;
      dirty_ = true;
    }
  }

  void on_resize() {
    settled_pending_ = true;  // new M and viewport
    dirty_ = true;
  }

  void zoom(int steps) {
    if (steps == 0) return;
    settings_.zoom = zoom_by(settings_.zoom, steps);
    settled_pending_ = true;
  }

  void rotate_about(Vec3 axis, double radians) {
    const Quaternion q = axis_angle(axis, radians);
    settings_.orientation = orthonormalise({rotate(q, settings_.orientation.direction), rotate(q, settings_.orientation.up)});
    settled_pending_ = true;
  }

  void adjust_window(const WindowLevel& wl) {
    wl_ = wl;
    auto_window_ = false;
    dirty_ = true;
  }

  // Layout-independent keys come as characters ('+' is shift-= on many
  // layouts); the rest as key codes.
  void on_char(unsigned int c) {
    switch (c) {
      case '+': case '=': zoom(1); break;
      case '-': case '_': zoom(-1); break;
      case '[': adjust_window(scale_window(wl_, -0.25)); break;
      case ']': adjust_window(scale_window(wl_, 0.25)); break;
      case ';': adjust_window(shift_level(wl_, -0.05)); break;
      case '\'': adjust_window(shift_level(wl_, 0.05)); break;
      default: break;
    }
  }

  void on_key(int key, int action, int mods) {
    if (action == GLFW_RELEASE) return;
    const ViewBasis b = make_view_basis(settings_.orientation.direction, settings_.orientation.up);
    switch (key) {
      case GLFW_KEY_ESCAPE: case GLFW_KEY_Q: glfwSetWindowShouldClose(window_, GLFW_TRUE); break;
      case GLFW_KEY_KP_ADD: zoom(1); break;
      case GLFW_KEY_KP_SUBTRACT: zoom(-1); break;
      case GLFW_KEY_R:
        settings_ = reset_view(settings_, options_.view);
        auto_window_ = !options_.window_level.has_value();
        if (options_.window_level) adjust_window({options_.window_level->level, options_.window_level->window, wl_.invert});
        settled_pending_ = true;
        break;
      case GLFW_KEY_1: case GLFW_KEY_2: case GLFW_KEY_3: case GLFW_KEY_4:
        set_levels(key - GLFW_KEY_0);
        break;
      case GLFW_KEY_L: set_levels(cycle_levels(settings_.levels, (mods & GLFW_MOD_SHIFT) ? -1 : 1, kMaxLevelsKey)); break;
      case GLFW_KEY_I: wl_.invert = !wl_.invert; dirty_ = true; break;
      case GLFW_KEY_A:
        if (current_.image.width > 0) adjust_window(auto_window_level(current_.image, wl_.invert));
        break;
      case GLFW_KEY_S: save(); break;
      // Arrow keys turn the object like a small drag would.
      case GLFW_KEY_LEFT: rotate_about(b.v, kArrowStepRadians); break;
      case GLFW_KEY_RIGHT: rotate_about(b.v, -kArrowStepRadians); break;
      case GLFW_KEY_UP: rotate_about(b.u, -kArrowStepRadians); break;
      case GLFW_KEY_DOWN: rotate_about(b.u, kArrowStepRadians); break;
      default: break;
    }
  }

  void set_levels(int levels) {
    if (levels == settings_.levels) return;
    settings_.levels = levels;
    settled_pending_ = true;
  }

  void save() {
    if (current_.image.width == 0) return;
    const std::string path = options_.save_prefix + "_r" + std::to_string(current_.stats.request_id) + "_s" +
                             std::to_string(current_.stats.stage) + ".exr";
    try {
      write_image(path, current_.image);
      status_.note = "saved " + path;
      std::printf("saved %s\n", path.c_str());
    } catch (const Error& e) {
      status_.note = std::string("save failed: ") + e.what();
      std::fprintf(stderr, "fwvr-viewer: %s\n", e.what());
    }
    dirty_ = true;
  }

  const ViewerOptions& options_;
  ViewSource& source_;
  GLFWwindow* window_;
  ViewSettings settings_;
  RequestThrottle throttle_;
  std::chrono::steady_clock::time_point start_;
  std::unique_ptr<GlDisplay> display_;  // GL objects: destroyed before the window
  WindowLevel wl_;
  bool auto_window_ = true;
  std::optional<ArcballDrag> drag_;
  bool wl_drag_ = false;
  WindowLevel wl_press_;
  double wl_x_ = 0, wl_y_ = 0;
  bool settled_pending_ = false;
  bool dirty_ = true;
  bool link_lost_ = false;
  bool screenshot_due_ = false;
  double last_sent_ms_ = 0;
  bool last_sent_interacting_ = false;
  uint64_t newest_request_ = 0;
  StageImage current_;
  HudStatus status_;
};

}  // namespace

int run_viewer(const ViewerOptions& options, ViewSource& source) {
  GlfwSession glfw;
  glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 3);
  glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
  glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GLFW_TRUE);
  std::unique_ptr<GLFWwindow, WindowDeleter> window(
      glfwCreateWindow(options.window_width, options.window_height, "fwvr-viewer", nullptr, nullptr));
  require(window != nullptr, "cannot create a window with an OpenGL 3.3 core context");
  glfwMakeContextCurrent(window.get());
  glfwSwapInterval(1);
  Viewer viewer(options, source, window.get());
  return viewer.run();
}

}  // namespace fwvr
