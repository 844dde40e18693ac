#include "render/contact_sheet.h"

#include <algorithm>
#include <cstring>

#include "bullet_fracture/error.h"
#include "render/label.h"

namespace bf::render {

std::vector<int> contactSheetFrames(int lastFrame, int count) {
  std::vector<int> frames;
  if (count <= 0 || lastFrame < 0) return frames;
  if (count == 1) return {lastFrame};
  for (int k = 0; k < count; ++k) {
    // Integer rounding of k lastFrame / (count - 1), exact for any int range used here.
    const long long num = 2LL * k * lastFrame + (count - 1);
    const int f = static_cast<int>(num / (2LL * (count - 1)));
    if (frames.empty() || frames.back() != f) frames.push_back(f);
  }
  return frames;
}

std::array<int, 2> contactSheetTileOrigin(int k, int tileWidth) {
  return {kSheetPadding + k * (tileWidth + kSheetPadding), kSheetPadding};
}

Image makeContactSheet(const std::vector<Image>& tiles, const std::vector<std::string>& captions,
                       Rgb8 background, Rgb8 textColour) {
  if (tiles.empty()) throw Error("contact sheet: no frames to show");
  if (!captions.empty() && captions.size() != tiles.size())
    throw Error("contact sheet: " + std::to_string(captions.size()) + " captions for " +
                std::to_string(tiles.size()) + " frames");
  const int w = tiles[0].width, h = tiles[0].height;
  for (const Image& t : tiles)
    if (t.width != w || t.height != h)
      throw Error("contact sheet: frames differ in size (" + std::to_string(w) + " x " +
                  std::to_string(h) + " and " + std::to_string(t.width) + " x " +
                  std::to_string(t.height) + ")");
  const int n = static_cast<int>(tiles.size());
  Image sheet(n * w + (n + 1) * kSheetPadding, h + 2 * kSheetPadding + kSheetCaptionHeight,
              background);
  for (int k = 0; k < n; ++k) {
    const std::array<int, 2> o = contactSheetTileOrigin(k, w);
    const Image& t = tiles[static_cast<std::size_t>(k)];
    for (int y = 0; y < h; ++y)
      std::memcpy(&sheet.rgb[sheet.offset(o[0], o[1] + y)], &t.rgb[t.offset(0, y)],
                  3 * static_cast<std::size_t>(w));
    if (captions.empty()) continue;
    const std::string& c = captions[static_cast<std::size_t>(k)];
    const int x = o[0] + (w - labelWidth(c, kSheetCaptionScale)) / 2;
    drawLabel(sheet, std::max(x, o[0]), o[1] + h + kSheetPadding / 2, c, kSheetCaptionScale,
              textColour);
  }
  return sheet;
}

}  // namespace bf::render
