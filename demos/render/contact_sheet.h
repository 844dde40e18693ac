#pragma once
/// \file contact_sheet.h
/// A row of frames side by side with a caption under each, like the papers' figure rows.
///
/// Layout (pixels): a margin of kSheetPadding around and between the tiles; under each tile a
/// caption strip of kSheetCaptionHeight. For N tiles of w x h:
/// width = N w + (N + 1) kSheetPadding, height = h + 2 kSheetPadding + kSheetCaptionHeight,
/// tile k's top-left corner at (kSheetPadding + k (w + kSheetPadding), kSheetPadding).

#include <array>
#include <string>
#include <vector>

#include "render/image.h"

namespace bf::render {

inline constexpr int kSheetPadding = 8;        ///< pixels around and between tiles
inline constexpr int kSheetCaptionScale = 2;   ///< image pixels per font pixel of captions
/// Height of the caption strip under the tiles, pixels (the font's height plus a margin).
inline constexpr int kSheetCaptionHeight = 7 * kSheetCaptionScale + kSheetPadding;

/// The frames a sheet of `count` tiles shows for a run whose frames are 0 .. lastFrame:
/// round(k lastFrame / (count - 1)) for k = 0 .. count - 1 (so the first and the last frame),
/// without repeats when there are fewer frames than tiles; {lastFrame} for count 1, nothing
/// for count 0.
std::vector<int> contactSheetFrames(int lastFrame, int count);

/// Top-left pixel (x, y) of tile `k` in a sheet of tiles `tileWidth` wide.
std::array<int, 2> contactSheetTileOrigin(int k, int tileWidth);

/// The sheet: `tiles` (all the same size, at least one) left to right on `background`, each
/// with `captions[k]` (may be empty; otherwise one per tile) centred under it in `textColour`.
/// Throws bf::Error if there is no tile, the tile sizes differ or the caption count is wrong.
Image makeContactSheet(const std::vector<Image>& tiles, const std::vector<std::string>& captions,
                       Rgb8 background, Rgb8 textColour);

}  // namespace bf::render
