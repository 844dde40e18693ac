#pragma once
/// \file label.h
/// Short text drawn into an image with a built-in 5 x 7 pixel font: enough for the time
/// stamps under contact-sheet tiles ("t = 0.250 s") without a font library.

#include <string>

#include "render/image.h"

namespace bf::render {

/// Glyph cell of the font, in font pixels: 5 wide plus 1 of spacing, 7 high.
inline constexpr int kGlyphAdvance = 6;
inline constexpr int kGlyphHeight = 7;  ///< font pixels

/// Width of `text` drawn at `scale` image pixels per font pixel, in image pixels.
int labelWidth(const std::string& text, int scale);

/// Draws `text` with its top-left corner at (x, y), each font pixel a scale x scale square of
/// `colour`; pixels outside the image are skipped. The font has the digits, '.', '-', '+',
/// '=', 'e', 's', 't' and ' '; any other character is left blank.
void drawLabel(Image& image, int x, int y, const std::string& text, int scale, Rgb8 colour);

}  // namespace bf::render
