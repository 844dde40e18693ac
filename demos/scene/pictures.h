#pragma once
/// \file pictures.h
/// The runner's pictures: a PNG per written frame and a contact sheet at the end, rendered
/// off-screen (demos/render) from snapshots the runner fills. Output only: nothing here
/// touches the simulation.

#include <memory>
#include <string>
#include <vector>

#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/world_def.h"
#include "render/camera.h"
#include "render/image.h"
#include "render/renderer.h"
#include "render/snapshot.h"
#include "scene/scene.h"

namespace bf::scene {

/// A FEM body's boundary (crack faces flagged) at its current positions, for the renderer.
render::SurfaceMesh surfaceSnapshot(const FemBody& body);

/// A scene rigid body's shape in its own frame, placed at the identity: round shapes and
/// boxes by their sizes, a convex hull triangulated (bf::geometry::convexHull), a mesh read
/// from its OBJ file (static meshes are left out of the automatic framing). Throws bf::Error
/// naming the file for a bad OBJ.
render::RigidShape rigidShapeSnapshot(const RigidShapeDef& shape, bool isStatic);

/// The ground as the renderer draws it (enabled as the scene's ground is).
render::GroundPlane groundSnapshot(const GroundDef& ground);

/// Name of the PNG of frame `frame` inside `<out>/frames/`: "frame_<frame:05d>.png".
std::string framePngName(int frame);

/// Renders and writes the pictures of one run with frames 0 .. lastFrame:
/// `<outDir>/frames/frame_<f>.png` for every frame the runner writes meshes for, and
/// `<outDir>/contact_sheet.png` showing output.contactSheetFrames frames at even spacing
/// (render::contactSheetFrames), each captioned with its simulated time. The camera is
/// output.camera, or the automatic framing of the first snapshot rendered (frame 0), and stays
/// fixed for the run so frames are comparable.
class Pictures {
 public:
  /// Creates `<outDir>/frames` and the renderer (output.imageWidth x output.imageHeight).
  /// Throws bf::Error if the folder cannot be made or the renderer fails.
  Pictures(const OutputDef& output, const std::string& outDir, int lastFrame);

  /// Whether frame `frame` is to be rendered: `written` (its meshes are written) or it is one
  /// of the contact sheet's frames.
  bool needs(int frame, bool written) const;

  /// Renders `snapshot` as frame `frame`; writes its PNG if `write`, keeps it for the sheet if
  /// it is one of the sheet's frames. Throws bf::Error naming the file if it cannot be written.
  void add(int frame, const render::Snapshot& snapshot, bool write);

  /// Writes contact_sheet.png from the sheet frames rendered so far (fewer than asked after a
  /// NaN stop); nothing if none was rendered. Returns whether it wrote the sheet.
  bool finish();

  /// The frames the contact sheet shows (for a run that reaches the last frame).
  const std::vector<int>& sheetFrames() const { return sheetFrames_; }

  /// Number of frame PNGs written so far.
  int pngsWritten() const { return written_; }

 private:
  OutputDef output_;
  std::string outDir_;
  std::string framesDir_;
  std::vector<int> sheetFrames_;
  render::Renderer renderer_;
  bool haveCamera_ = false;
  render::Camera camera_;
  std::vector<render::Image> tiles_;
  std::vector<std::string> captions_;
  int written_ = 0;
};

}  // namespace bf::scene
