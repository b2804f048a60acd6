#pragma once
// The viewer's status bar: what it says (hud_lines, from a HudStatus) and how
// the text becomes pixels (render_text, with the embedded bitmap font). Pure
// CPU code; gl_display uploads the coverage mask as a texture. The same
// stage numbers go to stdout as one line per stage (stage_line).

#include <cstdint>
#include <string>
#include <vector>

#include "client/viewer/window_level.h"

namespace fwvr {

// One line of text per row of cells, `scale` screen pixels per font pixel.
// Coverage row 0 is the top; 255 = ink, 0 = background.
struct HudBitmap {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> coverage;
  uint8_t at(int c, int r) const { return coverage[static_cast<size_t>(r) * width + c]; }
};

inline constexpr int kHudMargin = 2;  // font pixels around the text block

// Height in screen pixels of a bar of `lines` lines.
int hud_height(int lines, int scale);
// Characters that fit in `width` screen pixels.
int hud_columns(int width, int scale);
// `line` cut to at most `columns` characters; a cut line ends in '>'.
std::string fit_line(const std::string& line, int columns);
// Renders `lines` (each fitted to the width) into a width x hud_height mask.
HudBitmap render_text(const std::vector<std::string>& lines, int width, int scale);

// What the status bar shows. Units in the names.
struct HudStatus {
  std::string link;             // "127.0.0.1:7070 phantom (64x64x64)" or the error that ended it
  bool connected = false;
  bool have_stage = false;      // false until the first stage of any view arrived
  uint64_t request_id = 0;
  int stage = 0;                // 0 = approximation, J = all details
  int stages = 1;               // J + 1 stages of this request (interacting: 1); shown as the last, J
  int level = 0;                // finest detail level included (J + 1: the approximation alone)
  bool interacting = false;
  bool complete = false;        // the last stage of the request is shown
  uint64_t bytes = 0;           // received for this request so far
  double latency_ms = 0;        // request sent -> this stage shown
  double reconstruct_ms = 0;    // FWR + inverse FFT of this stage
  double link_kbit_s = 0;       // measured throughput of this request (0: unknown)
  bool coded = false;           // protocol v3 coded view: bytes and the estimated PSNR instead of stages
  double psnr_db = 0;           // the server's estimate for the bytes shown
  int size = 0;                 // M
  double pixel_size = 0;        // s, world units
  int levels = 0;               // J requested
  std::string wavelet;
  WindowLevel window_level;
  bool waiting = false;         // a request newer than the shown stage is in flight
  std::string note;             // last transient message ("saved x.exr")
};

inline constexpr int kHudLines = 3;
// kHudLines lines: the stage, the view, the link (and the last note).
std::vector<std::string> hud_lines(const HudStatus& status);
// The stdout line of one stage, e.g.
// "stage req 3 1/4 level 3 bytes 5120 latency 12.4 ms fwr 1.1 ms settled".
std::string stage_line(const HudStatus& status);

}  // namespace fwvr
