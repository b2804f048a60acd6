#include "client/viewer/hud.h"

#include <algorithm>
#include <cstdio>

#include "client/viewer/bitmap_font.h"

namespace fwvr {
namespace {

template <typename... Args>
std::string format(const char* fmt, Args... args) {
  char buffer[512];
  std::snprintf(buffer, sizeof buffer, fmt, args...);
  return buffer;
}

std::string kilobytes(uint64_t bytes) {
  return bytes < 10240 ? format("%.1f kB", bytes / 1024.0) : format("%.0f kB", bytes / 1024.0);
}

std::string rate(double kbit_s) {
  if (!(kbit_s > 0)) return "link ?";
  return kbit_s < 1000 ? format("%.0f kbit/s", kbit_s) : format("%.2f Mbit/s", kbit_s / 1000);
}

}  // namespace

int hud_height(int lines, int scale) { return (lines * kCellHeight + 2 * kHudMargin) * scale; }

int hud_columns(int width, int scale) {
  return std::max(0, (width / std::max(scale, 1) - 2 * kHudMargin) / kCellWidth);
}

std::string fit_line(const std::string& line, int columns) {
  if (columns <= 0) return {};
  if (static_cast<int>(line.size()) <= columns) return line;
  return line.substr(0, columns - 1) + ">";
}

HudBitmap render_text(const std::vector<std::string>& lines, int width, int scale) {
  scale = std::max(scale, 1);
  HudBitmap bitmap;
  bitmap.width = std::max(width, 0);
  bitmap.height = hud_height(static_cast<int>(lines.size()), scale);
  bitmap.coverage.assign(static_cast<size_t>(bitmap.width) * bitmap.height, 0);
  const int columns = hud_columns(bitmap.width, scale);
  for (size_t l = 0; l < lines.size(); ++l) {
    const std::string text = fit_line(lines[l], columns);
    const int y0 = (kHudMargin + static_cast<int>(l) * kCellHeight + 1) * scale;
    for (size_t i = 0; i < text.size(); ++i) {
      const int x0 = (kHudMargin + static_cast<int>(i) * kCellWidth) * scale;
      for (int row = 0; row < kGlyphHeight; ++row)
        for (int col = 0; col < kGlyphWidth; ++col) {
          if (!glyph_pixel(text[i], col, row)) continue;
          for (int sy = 0; sy < scale; ++sy)
            for (int sx = 0; sx < scale; ++sx) {
              const int x = x0 + col * scale + sx, y = y0 + row * scale + sy;
              if (x < bitmap.width && y < bitmap.height)
                bitmap.coverage[static_cast<size_t>(y) * bitmap.width + x] = 255;
            }
        }
    }
  }
  return bitmap;
}

std::vector<std::string> hud_lines(const HudStatus& s) {
  std::string stage;
  if (!s.have_stage) {
    stage = s.connected ? "waiting for the first stage" : "not connected";
  } else if (s.coded) {
    stage = format("coded %s  %.1f dB  %.0f ms  fwr %.1f ms  %s", kilobytes(s.bytes).c_str(), s.psnr_db,
                   s.latency_ms, s.reconstruct_ms, s.interacting ? "moving" : (s.complete ? "done" : "refining"));
    if (s.waiting) stage += " ...";
  } else {
    // Stage k/K: k from 0 (the approximation) to K = J, as in fwvr-render,
    // the client's JSON log and the saved file names (docs/method.md).
    stage = format("stage %d/%d  level %d  %s  %.0f ms  fwr %.1f ms  %s", s.stage, s.stages - 1, s.level,
                   kilobytes(s.bytes).c_str(), s.latency_ms, s.reconstruct_ms,
                   s.interacting ? "moving" : (s.complete ? "done" : "refining"));
    if (s.waiting) stage += " ...";
  }
  const WindowLevel& wl = s.window_level;
  std::string view = format("req %llu  M %d  s %.3g  %s J %d  W %.3g L %.3g%s",
                            static_cast<unsigned long long>(s.request_id), s.size, s.pixel_size,
                            s.wavelet.c_str(), s.levels, wl.window, wl.level, wl.invert ? " inv" : "");
  std::string link = s.link + "  " + rate(s.link_kbit_s);
  if (!s.note.empty()) link += "  " + s.note;
  return {stage, view, link};
}

std::string stage_line(const HudStatus& s) {
  if (s.coded) {
    return format("coded req %llu refresh %d bytes %llu psnr %.1f dB latency %.1f ms fwr %.2f ms %s",
                  static_cast<unsigned long long>(s.request_id), s.stage, static_cast<unsigned long long>(s.bytes),
                  s.psnr_db, s.latency_ms, s.reconstruct_ms,
                  s.interacting ? "interacting" : (s.complete ? "final" : "settled"));
  }
  return format("stage req %llu %d/%d level %d bytes %llu latency %.1f ms fwr %.2f ms %s",
                static_cast<unsigned long long>(s.request_id), s.stage, s.stages - 1, s.level,
                static_cast<unsigned long long>(s.bytes), s.latency_ms, s.reconstruct_ms,
                s.interacting ? "interacting" : (s.complete ? "final" : "settled"));
}

}  // namespace fwvr
