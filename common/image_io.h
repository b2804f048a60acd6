#pragma once
// Writing and reading fwvr::Image files, chosen by extension
// (case-insensitive):
//   .exr  OpenEXR, one FLOAT (32-bit) channel "Y", ZIP compression; lossless,
//         the format for results that are compared later.
//   .pfm  Portable Float Map, greyscale "Pf": header "Pf\n<w> <h>\n-1\n", then
//         little-endian float32 rows, BOTTOM row first (the PFM convention;
//         Image row 0 is the top, so rows are written in reverse). On reading,
//         the sign of the scale gives the byte order (negative = little).
//   .png  greyscale, 16-bit (or 8-bit when the window asks), for looking at
//         (write only): pixel values are mapped linearly from a window
//         [lo, hi] to 0..65535 (0..255) and clamped; by default the window
//         is min..max of the finite pixels and the depth 16. Written by
//         libpng (no gamma or colour chunks: the samples are the window's
//         linear map).
// Image row 0 is the top row in every format (EXR and PNG store top first).
// Every failure is a fwvr::Error whose message starts with the path.

#include <string>

#include "common/image.h"

namespace fwvr {

// Largest image accepted on reading, per side and in total (1 GiB of float):
// a header claiming more is treated as corrupt.
inline constexpr int kMaxImageSide = 1 << 16;
inline constexpr long long kMaxImagePixels = 1LL << 28;

// Grey mapping of a PNG: value lo -> black, hi -> white, clamped outside;
// with invert = true lo -> white, hi -> black (the inverted grey of the
// paper's figures, dense material dark). NaN pixels become black (white when
// inverted). lo < hi, both finite. Sample = round(t (2^bits - 1)) with
// t = clamp((x - lo) / (hi - lo), 0, 1) (1 - t when inverted).
struct PngWindow {
  float lo = 0.f;
  float hi = 1.f;
  bool invert = false;
  int bits = 16;  // 8 or 16
};

// min..max over the finite pixels; a constant image gets [v, v + 1] (so it
// shows black), an image with no finite pixel [0, 1].
PngWindow auto_window(const Image& image, bool invert = false);

// Writes by extension (.exr, .pfm, .png with auto_window). Unknown
// extension, an empty image or one whose pixel count does not match its
// size, and I/O failures raise fwvr::Error.
void write_image(const std::string& path, const Image& image);

// Writes a PNG with an explicit window; `path` must end in .png.
void write_image(const std::string& path, const Image& image, const PngWindow& window);

// Reads .exr (channel "Y", or the only channel of a one-channel file, any
// pixel type, converted to float; data window origin ignored) and .pfm
// (greyscale "Pf" only; exact file size required). Errors: missing file,
// bad header, truncated data, unknown extension.
Image read_image(const std::string& path);

}  // namespace fwvr
