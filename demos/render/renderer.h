#pragma once
/// \file renderer.h
/// Off-screen OpenGL rendering of a Snapshot with Mesa's OSMesa (software, no display): fixed-
/// function pipeline, depth test, two directional lights fixed to the camera plus ambient
/// (Lambert, no specular), flat-shaded facets, a checkered ground, optional supersampling.
/// Deterministic: the same snapshot, camera and settings give the same bytes.

#include <memory>

#include "render/camera.h"
#include "render/image.h"
#include "render/snapshot.h"

namespace bf::render {

/// The colours of a picture, 8-bit sRGB. Lit surfaces are these times the light they get:
/// 0.3 ambient plus the two lights' Lambert terms; a face squarely facing the camera gets
/// 0.985, never more than its colour.
struct Palette {
  Rgb8 surface{204, 204, 204};      ///< original surface: light grey (fracture.mtl's 0.8)
  Rgb8 crack{230, 89, 38};          ///< crack faces: orange-red (fracture.mtl's 0.9 0.35 0.15)
  Rgb8 rigid{77, 128, 217};         ///< the scene's rigid bodies: steel blue
  Rgb8 groundLight{150, 146, 134};  ///< ground checker, light squares
  Rgb8 groundDark{122, 119, 109};   ///< ground checker, dark squares
  Rgb8 background{46, 56, 69};      ///< sky: dark slate (unlit, everywhere nothing is drawn)
};

/// How pictures are made.
struct RenderSettings {
  int width = 640;       ///< image width, pixels, in [1, 8192]
  int height = 480;      ///< image height, pixels, in [1, 8192]
  /// Samples per pixel along each axis (antialiasing by a box filter over supersample^2
  /// samples), in [1, 4]; lowered automatically so the drawing buffer stays within 8192.
  int supersample = 2;
  /// false: no lighting, every face in its palette colour exactly (for tests and masks).
  bool lighting = true;
  Palette palette;       ///< colours
};

/// Throws bf::Error naming the field ("render settings: width ...") if out of range.
void validateSettings(const RenderSettings& s);

/// The GL side of rendering: one OSMesa context and its drawing buffer. Not copyable; make
/// one per run and reuse it for every frame (making a context costs milliseconds).
class Renderer {
 public:
  /// Creates the off-screen context for `settings`. Throws bf::Error if the settings are
  /// invalid or OSMesa cannot create a context.
  explicit Renderer(const RenderSettings& settings);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /// Draws `snapshot` as seen by `camera` (validated: throws bf::Error naming "camera").
  /// Meshes get the surface or crack colour per triangle, rigid bodies the rigid colour, the
  /// ground (if enabled) a checkerboard of squares of a round size (1, 2 or 5 times a power
  /// of ten metres, at least three across half the view) centred below the target, out to
  /// about eight times half the view's height at the target.
  /// Floating-point traps the caller enabled are held off while Mesa runs, and restored.
  Image render(const Snapshot& snapshot, const Camera& camera);

  /// The settings it was made with.
  const RenderSettings& settings() const { return settings_; }

 private:
  struct Context;  // OSMesa state, kept out of this header
  RenderSettings settings_;
  int samples_ = 1;  // supersample actually used
  std::unique_ptr<Context> context_;
};

}  // namespace bf::render
