#pragma once
/// \file image.h
/// An 8-bit RGB image in memory, rows top to bottom: what the renderer produces, the PNG
/// writer stores and the contact sheet is assembled from.

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace bf::render {

/// An 8-bit sRGB colour.
using Rgb8 = std::array<std::uint8_t, 3>;

/// width x height pixels, 3 bytes each (R, G, B), row 0 at the top.
struct Image {
  int width = 0;                    ///< pixels
  int height = 0;                   ///< pixels
  std::vector<std::uint8_t> rgb;    ///< 3 width height bytes, row-major from the top row

  Image() = default;
  /// A width x height image filled with `fill`.
  Image(int w, int h, Rgb8 fill = {0, 0, 0})
      : width(w), height(h), rgb(static_cast<std::size_t>(w) * static_cast<std::size_t>(h) * 3) {
    for (std::size_t i = 0; i < rgb.size(); i += 3) {
      rgb[i] = fill[0];
      rgb[i + 1] = fill[1];
      rgb[i + 2] = fill[2];
    }
  }
  /// Byte offset of pixel (x, y); x to the right, y down from the top row.
  std::size_t offset(int x, int y) const {
    return 3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                static_cast<std::size_t>(x));
  }
  /// Pixel (x, y).
  Rgb8 at(int x, int y) const {
    const std::size_t o = offset(x, y);
    return {rgb[o], rgb[o + 1], rgb[o + 2]};
  }
  /// Sets pixel (x, y).
  void set(int x, int y, Rgb8 c) {
    const std::size_t o = offset(x, y);
    rgb[o] = c[0];
    rgb[o + 1] = c[1];
    rgb[o + 2] = c[2];
  }
};

}  // namespace bf::render
