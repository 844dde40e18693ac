#include "render/png_io.h"

#include <png.h>

#include <cstring>

#include "bullet_fracture/error.h"

namespace bf::render {

// libpng's simplified API: it does its own setjmp/longjmp error handling inside libpng and
// reports failures in png_image::message, so no C++ frame is ever jumped over.

void writePng(const std::string& path, const Image& image) {
  if (image.width <= 0 || image.height <= 0)
    throw Error(path + ": cannot write an empty image (" + std::to_string(image.width) + " x " +
                std::to_string(image.height) + " pixels)");
  if (image.rgb.size() != image.offset(0, image.height))
    throw Error(path + ": image buffer holds " + std::to_string(image.rgb.size()) +
                " bytes, expected " + std::to_string(image.offset(0, image.height)));
  png_image png;
  std::memset(&png, 0, sizeof png);
  png.version = PNG_IMAGE_VERSION;
  png.width = static_cast<png_uint_32>(image.width);
  png.height = static_cast<png_uint_32>(image.height);
  png.format = PNG_FORMAT_RGB;
  png.flags = PNG_IMAGE_FLAG_FAST;  // quick zlib settings: frames are many, disks are big
  const int ok = png_image_write_to_file(&png, path.c_str(), /*convert_to_8bit=*/0,
                                         image.rgb.data(), /*row_stride=*/3 * image.width,
                                         /*colormap=*/nullptr);
  const std::string message = png.message;
  png_image_free(&png);
  if (ok == 0) throw Error(path + ": cannot write PNG: " + message);
}

Image readPng(const std::string& path) {
  png_image png;
  std::memset(&png, 0, sizeof png);
  png.version = PNG_IMAGE_VERSION;
  if (png_image_begin_read_from_file(&png, path.c_str()) == 0) {
    const std::string message = png.message;
    png_image_free(&png);
    throw Error(path + ": cannot read PNG: " + message);
  }
  png.format = PNG_FORMAT_RGB;
  Image out(static_cast<int>(png.width), static_cast<int>(png.height));
  const int ok = png_image_finish_read(&png, /*background=*/nullptr, out.rgb.data(),
                                       /*row_stride=*/3 * out.width, /*colormap=*/nullptr);
  const std::string message = png.message;
  png_image_free(&png);
  if (ok == 0) throw Error(path + ": cannot read PNG: " + message);
  return out;
}

}  // namespace bf::render
