// HUD: the embedded font, text layout into the coverage mask, line fitting
// and the status text.

#include <catch2/catch.hpp>

#include "client/viewer/bitmap_font.h"
#include "client/viewer/hud.h"

using namespace fwvr;

TEST_CASE("every printable character has a glyph inside its 5 x 7 box", "[viewer]") {
  for (int c = 33; c <= 126; ++c) {
    int ink = 0;
    for (int r = 0; r < kGlyphHeight; ++r)
      for (int col = 0; col < kGlyphWidth; ++col) ink += glyph_pixel(static_cast<char>(c), col, r);
    INFO("character " << static_cast<char>(c));
    CHECK(ink > 0);
  }
  for (int r = 0; r < kGlyphHeight; ++r)
    for (int col = 0; col < kGlyphWidth; ++col) CHECK_FALSE(glyph_pixel(' ', col, r));
  CHECK_FALSE(glyph_pixel('A', -1, 0));
  CHECK_FALSE(glyph_pixel('A', 0, kGlyphHeight));
  // Lower case is drawn as upper case; unknown bytes as '?'.
  for (int r = 0; r < kGlyphHeight; ++r)
    for (int col = 0; col < kGlyphWidth; ++col) {
      CHECK(glyph_pixel('k', col, r) == glyph_pixel('K', col, r));
      CHECK(glyph_pixel('\x01', col, r) == glyph_pixel('?', col, r));
    }
  // '1' is a vertical stroke in column 2 with a foot: a spot check of the art.
  CHECK(glyph_pixel('1', 2, 3));
  CHECK_FALSE(glyph_pixel('1', 0, 3));
  CHECK(glyph_pixel('1', 1, 6));
}

TEST_CASE("render_text places glyphs cell by cell at the given scale", "[viewer]") {
  const int scale = 2;
  const HudBitmap b = render_text({"1", "A1"}, 200, scale);
  CHECK(b.width == 200);
  CHECK(b.height == hud_height(2, 2));
  CHECK(b.height == (2 * kCellHeight + 2 * kHudMargin) * scale);
  // Glyph pixel (col, row) of character i on line l covers the scale x scale
  // block at x = (margin + 6 i + col) s, y = (margin + 9 l + 1 + row) s.
  auto ink = [&](int line, int i, int col, int row) {
    const int x = (kHudMargin + kCellWidth * i + col) * scale;
    const int y = (kHudMargin + kCellHeight * line + 1 + row) * scale;
    return b.at(x, y) == 255 && b.at(x + 1, y + 1) == 255;
  };
  for (int row = 0; row < kGlyphHeight; ++row)
    for (int col = 0; col < kGlyphWidth; ++col) {
      CHECK(ink(0, 0, col, row) == glyph_pixel('1', col, row));
      CHECK(ink(1, 0, col, row) == glyph_pixel('A', col, row));
      CHECK(ink(1, 1, col, row) == glyph_pixel('1', col, row));
    }
  // Total ink = sum of glyph pixels x scale^2.
  int total = 0, expected = 0;
  for (uint8_t v : b.coverage) total += v == 255;
  for (char c : std::string("1A1"))
    for (int row = 0; row < kGlyphHeight; ++row)
      for (int col = 0; col < kGlyphWidth; ++col) expected += glyph_pixel(c, col, row);
  CHECK(total == expected * scale * scale);
}

TEST_CASE("lines longer than the bar are cut with a marker", "[viewer]") {
  CHECK(hud_columns(6 * 10 + 2 * kHudMargin, 1) == 10);
  CHECK(hud_columns(2 * (6 * 10 + 2 * kHudMargin), 2) == 10);
  CHECK(hud_columns(1, 1) == 0);
  CHECK(fit_line("0123456789", 10) == "0123456789");
  CHECK(fit_line("0123456789A", 10) == "012345678>");
  CHECK(fit_line("abc", 0).empty());
  // Nothing is drawn outside the bitmap, whatever the text.
  const HudBitmap b = render_text({std::string(500, '#')}, 37, 3);
  CHECK(b.coverage.size() == static_cast<size_t>(37 * b.height));
}

TEST_CASE("status text reports stage, bytes, latency and link", "[viewer]") {
  HudStatus s;
  s.link = "127.0.0.1:7070 phantom";
  s.connected = true;
  CHECK(hud_lines(s)[0] == "waiting for the first stage");
  s.have_stage = true;
  s.request_id = 4;
  s.stage = 1;
  s.stages = 4;
  s.level = 3;
  s.bytes = 20480;
  s.latency_ms = 142.4;
  s.reconstruct_ms = 1.25;
  s.link_kbit_s = 1150;
  s.size = 256;
  s.pixel_size = 0.5;
  s.levels = 3;
  s.wavelet = "haar";
  s.window_level = {10, 4, true};
  const auto lines = hud_lines(s);
  REQUIRE(lines.size() == static_cast<size_t>(kHudLines));
  CHECK(lines[0] == "stage 1/3  level 3  20 kB  142 ms  fwr 1.2 ms  refining");  // 0-based, as the JSON log
  CHECK(lines[1] == "req 4  M 256  s 0.5  haar J 3  W 4 L 10 inv");
  CHECK(lines[2] == "127.0.0.1:7070 phantom  1.15 Mbit/s");
  s.note = "saved a.exr";
  s.waiting = true;
  CHECK(hud_lines(s)[0].ends_with("refining ..."));
  CHECK(hud_lines(s)[2].ends_with("Mbit/s  saved a.exr"));
  // Each line fits 60 columns, the width the viewer sizes the bar for.
  for (const auto& line : hud_lines(s)) CHECK(line.size() <= 60);
  s.complete = true;
  s.stage = 3;
  s.level = 1;
  CHECK(stage_line(s) == "stage req 4 3/3 level 1 bytes 20480 latency 142.4 ms fwr 1.25 ms final");
  s.interacting = true;
  CHECK(stage_line(s).find("interacting") != std::string::npos);
}
