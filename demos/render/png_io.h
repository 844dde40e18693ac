#pragma once
/// \file png_io.h
/// Writes and reads 8-bit RGB PNG files with libpng.

#include <string>

#include "render/image.h"

namespace bf::render {

/// Writes `image` as an 8-bit RGB PNG (no interlacing, libpng's fast zlib settings, no time
/// stamp, so the same image gives the same bytes). Throws bf::Error "<path>: ..." if the file cannot be
/// written or the image is empty or inconsistent.
void writePng(const std::string& path, const Image& image);

/// Reads a PNG of any bit depth and colour type, converted to 8-bit RGB (alpha dropped, grey
/// expanded, 16-bit stripped). Throws bf::Error "<path>: ..." for a missing or malformed file.
Image readPng(const std::string& path);

}  // namespace bf::render
