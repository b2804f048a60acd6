#pragma once
// Hand-written on purpose: 95 glyphs in the source need no font file, no FreeType, no licence to carry.
// A 5 x 7 bitmap font embedded in the program (drawn for fwvr; no font files,
// no licence to carry). It covers printable ASCII 32..126; lower-case letters
// are drawn with the upper-case glyphs and anything else as '?'. Glyphs sit in
// a 6 x 9 cell: one column and two rows of spacing.

namespace fwvr {

inline constexpr int kGlyphWidth = 5;
inline constexpr int kGlyphHeight = 7;
inline constexpr int kCellWidth = 6;
inline constexpr int kCellHeight = 9;

// True when font pixel (col, row) of `c`'s glyph is ink; row 0 is the top.
// Out-of-glyph coordinates are blank.
bool glyph_pixel(char c, int col, int row);

}  // namespace fwvr
