#include "scene/pictures.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>

#include "bullet_fracture/error.h"
#include "bullet_fracture/geometry/convex_polytope.h"
#include "render/contact_sheet.h"
#include "render/png_io.h"

namespace bf::scene {

namespace {

namespace fs = std::filesystem;

render::RenderSettings settingsFor(const OutputDef& o) {
  render::RenderSettings s;
  s.width = o.imageWidth;
  s.height = o.imageHeight;
  return s;
}

std::string caption(double time) {
  char text[32];
  std::snprintf(text, sizeof text, "t = %.3f s", time);
  return text;
}

}  // namespace

render::SurfaceMesh surfaceSnapshot(const FemBody& body) {
  render::SurfaceMesh m;
  const Points& x = body.nodes().positions;
  m.positions.reserve(static_cast<std::size_t>(x.cols()));
  for (Eigen::Index i = 0; i < x.cols(); ++i) m.positions.emplace_back(x.col(i));
  m.triangles.assign(body.surface().begin(), body.surface().end());
  m.crack = body.surfaceIsCrack();
  return m;
}

render::RigidShape rigidShapeSnapshot(const RigidShapeDef& shape, bool isStatic) {
  using K = RigidShapeDef::Kind;
  using R = render::RigidShape::Kind;
  render::RigidShape r;
  switch (shape.kind) {
    case K::Sphere:
      r.kind = R::Sphere;
      r.radius = shape.radius;
      break;
    case K::Box:
      r.kind = R::Box;
      r.halfExtents = shape.halfExtents;
      break;
    case K::Capsule:
      r.kind = R::Capsule;
      r.radius = shape.radius;
      r.halfHeight = shape.halfHeight;
      break;
    case K::Cylinder:
      r.kind = R::Cylinder;
      r.radius = shape.radius;
      r.halfHeight = shape.halfHeight;
      break;
    case K::ConvexHull: {
      r.kind = R::Mesh;
      const geometry::ConvexPolytope hull = geometry::convexHull(shape.points);
      if (!hull.hasFaceLoops()) throw Error("convex hull: no face loops to draw");
      r.vertices.assign(hull.vertices.begin(), hull.vertices.end());
      // Each face loop (counter-clockwise from outside) as a fan.
      for (int f = 0; f < hull.faceCount(); ++f) {
        const std::int32_t b = hull.faceStart[static_cast<std::size_t>(f)];
        const std::int32_t e = hull.faceStart[static_cast<std::size_t>(f) + 1];
        for (std::int32_t k = b + 1; k + 1 < e; ++k)
          r.triangles.push_back({hull.faceVertices[static_cast<std::size_t>(b)],
                                 hull.faceVertices[static_cast<std::size_t>(k)],
                                 hull.faceVertices[static_cast<std::size_t>(k) + 1]});
      }
      break;
    }
    case K::Mesh: {
      r.kind = R::Mesh;
      const TriangleSoup soup = readObjTriangles(shape.path);
      r.vertices.assign(soup.vertices.begin(), soup.vertices.end());
      r.triangles = soup.triangles;
      r.framed = !isStatic;
      break;
    }
  }
  return r;
}

render::GroundPlane groundSnapshot(const GroundDef& ground) {
  render::GroundPlane g;
  g.enabled = ground.enabled;
  g.normal = ground.normal.normalized();
  g.height = ground.height;
  return g;
}

std::string framePngName(int frame) {
  char name[32];
  std::snprintf(name, sizeof name, "frame_%05d.png", frame);
  return name;
}

Pictures::Pictures(const OutputDef& output, const std::string& outDir, int lastFrame)
    : output_(output),
      outDir_(outDir),
      framesDir_((fs::path(outDir) / "frames").string()),
      sheetFrames_(render::contactSheetFrames(lastFrame, output.contactSheetFrames)),
      renderer_(settingsFor(output)) {
  std::error_code ec;
  fs::create_directories(framesDir_, ec);
  if (ec) throw Error(framesDir_ + ": cannot create directory: " + ec.message());
  if (output.camera) {
    camera_ = *output.camera;
    haveCamera_ = true;
  }
}

bool Pictures::needs(int frame, bool written) const {
  return written || std::binary_search(sheetFrames_.begin(), sheetFrames_.end(), frame);
}

void Pictures::add(int frame, const render::Snapshot& snapshot, bool write) {
  if (!haveCamera_) {
    camera_ = render::autoCamera(snapshot, static_cast<double>(output_.imageWidth) /
                                               output_.imageHeight);
    haveCamera_ = true;
  }
  render::Image image = renderer_.render(snapshot, camera_);
  if (write) {
    render::writePng((fs::path(framesDir_) / framePngName(frame)).string(), image);
    ++written_;
  }
  if (std::binary_search(sheetFrames_.begin(), sheetFrames_.end(), frame)) {
    tiles_.push_back(std::move(image));
    captions_.push_back(caption(snapshot.time));
  }
}

bool Pictures::finish() {
  if (tiles_.empty()) return false;
  const render::Palette& p = renderer_.settings().palette;
  const render::Image sheet =
      render::makeContactSheet(tiles_, captions_, render::Rgb8{24, 24, 24}, p.surface);
  render::writePng((fs::path(outDir_) / "contact_sheet.png").string(), sheet);
  return true;
}

}  // namespace bf::scene
