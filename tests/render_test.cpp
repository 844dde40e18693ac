// The off-screen renderer (demos/render): what lands on which pixel, derived from the pinhole
// camera model; colours of surface, crack and rigid faces; determinism; PNG round trip; the
// contact sheet's layout.
#ifdef BF_HAVE_SCENE

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "bullet_fracture/error.h"
#include "render/camera.h"
#include "render/contact_sheet.h"
#include "render/png_io.h"
#include "render/renderer.h"
#include "render/snapshot.h"
#include "support/scratch_dir.h"

namespace bf::render {
namespace {

namespace fs = std::filesystem;

// An axis-aligned cube of edge `edge` centred at `centre`, outward-wound, 12 triangles;
// `frontCrack` flags the two triangles of the +z face as crack faces.
SurfaceMesh cube(double edge, const Eigen::Vector3d& centre, bool frontCrack = false) {
  SurfaceMesh m;
  const double h = 0.5 * edge;
  for (int i = 0; i < 8; ++i)
    m.positions.push_back(centre + Eigen::Vector3d((i & 1) ? h : -h, (i & 2) ? h : -h,
                                                   (i & 4) ? h : -h));
  // Corner i has x = bit 0, y = bit 1, z = bit 2.
  m.triangles = {{0, 2, 3}, {0, 3, 1},   // -z
                 {4, 5, 7}, {4, 7, 6},   // +z
                 {0, 1, 5}, {0, 5, 4},   // -y
                 {2, 6, 7}, {2, 7, 3},   // +y
                 {0, 4, 6}, {0, 6, 2},   // -x
                 {1, 3, 7}, {1, 7, 5}};  // +x
  m.crack.assign(12, 0);
  if (frontCrack) m.crack[2] = m.crack[3] = 1;
  return m;
}

// Looking down -z at the origin from z = distance.
Camera frontCamera(double distance, double fovDeg = 40.0) {
  Camera c;
  c.eye = Eigen::Vector3d(0.0, 0.0, distance);
  c.target = Eigen::Vector3d::Zero();
  c.up = Eigen::Vector3d::UnitY();
  c.fovDeg = fovDeg;
  return c;
}

RenderSettings unlit(int w, int h) {
  RenderSettings s;
  s.width = w;
  s.height = h;
  s.lighting = false;
  return s;
}

// Pinhole model, written out independently of render::projectToPixel: a point at lateral
// offset `offset` and depth `depth` in front of the camera lies offset / (depth tan(fov/2))
// half-heights from the image centre.
double pixelsFromCentre(double offset, double depth, double fovDeg, int height) {
  return offset / (depth * std::tan(0.5 * fovDeg * kPi / 180.0)) * (0.5 * height);
}

class RenderTest : public ::testing::Test {
 protected:
  test::ScratchDir scratch_{"bf_render_test"};
  fs::path dir_ = scratch_.path();
};

TEST_F(RenderTest, UnitCubeCoversItsProjectedSquareAndNothingElse) {
  const int w = 160, h = 120;
  Renderer r(unlit(w, h));
  const Camera cam = frontCamera(5.0);
  Snapshot s;
  s.meshes.push_back(cube(1.0, Eigen::Vector3d::Zero()));
  const Image img = r.render(s, cam);
  ASSERT_EQ(img.width, w);
  ASSERT_EQ(img.height, h);
  const Palette p;
  // The silhouette is the front face (z = 0.5, depth 4.5); the back face projects smaller.
  const double half = pixelsFromCentre(0.5, 4.5, cam.fovDeg, h);
  ASSERT_GT(half, 10.0);  // enough pixels for the margins below
  const int cx = w / 2, cy = h / 2;  // the optical axis hits the corner of these pixels
  EXPECT_EQ(img.at(cx, cy), p.surface);
  EXPECT_EQ(img.at(cx - 1, cy - 1), p.surface);
  // Three pixels inside each edge of the square: surface; three outside: background.
  const int in = static_cast<int>(std::floor(half)) - 3;
  const int out = static_cast<int>(std::ceil(half)) + 3;
  for (const int d : {-1, 1}) {
    EXPECT_EQ(img.at(cx + d * in, cy), p.surface) << "x offset " << d * in;
    EXPECT_EQ(img.at(cx, cy + d * in), p.surface) << "y offset " << d * in;
    EXPECT_EQ(img.at(cx + d * out, cy), p.background) << "x offset " << d * out;
    EXPECT_EQ(img.at(cx, cy + d * out), p.background) << "y offset " << d * out;
  }
  EXPECT_EQ(img.at(0, 0), p.background);
  EXPECT_EQ(img.at(w - 1, h - 1), p.background);
}

TEST_F(RenderTest, ProjectionAgreesWithThePinholeModel) {
  const Camera cam = frontCamera(5.0, 50.0);
  const int w = 200, h = 100;
  const Eigen::Vector3d p(0.3, -0.2, 1.0);  // depth 4 in front of the eye
  const Eigen::Vector3d px = projectToPixel(cam, w, h, p);
  // Square pixels: the same focal length in pixels on both axes.
  EXPECT_NEAR(px.x(), 0.5 * w + pixelsFromCentre(0.3, 4.0, cam.fovDeg, h), 1e-9);
  EXPECT_NEAR(px.y(), 0.5 * h + pixelsFromCentre(0.2, 4.0, cam.fovDeg, h), 1e-9);
  EXPECT_NEAR(px.z(), 4.0, 1e-12);
}

TEST_F(RenderTest, CrackFacesFacingTheCameraShowTheCrackColour) {
  const Palette p;
  Snapshot s;
  s.meshes.push_back(cube(1.0, Eigen::Vector3d::Zero(), /*frontCrack=*/true));
  {
    Renderer r(unlit(64, 48));
    const Image img = r.render(s, frontCamera(5.0));
    EXPECT_EQ(img.at(32, 24), p.crack);
  }
  // Lit, the crack face keeps its hue (red over green over blue, clearly), the surface its
  // grey (equal channels), between the ambient light's third and the full colour that a face
  // squarely facing the camera at most gets.
  RenderSettings lit;
  lit.width = 64;
  lit.height = 48;
  Renderer r(lit);
  const Image crack = r.render(s, frontCamera(5.0));
  const Rgb8 c = crack.at(32, 24);
  EXPECT_GT(c[0], c[1] + 60) << int(c[0]) << " " << int(c[1]) << " " << int(c[2]);
  EXPECT_GT(c[1], c[2] + 20);
  s.meshes[0].crack.assign(12, 0);
  const Rgb8 g = r.render(s, frontCamera(5.0)).at(32, 24);
  EXPECT_EQ(g[0], g[1]);
  EXPECT_EQ(g[1], g[2]);
  EXPECT_GT(g[0], p.surface[0] / 3);
  EXPECT_LE(g[0], p.surface[0]);
}

TEST_F(RenderTest, RigidShapesShowTheRigidColourWhereTheyProject) {
  const Palette p;
  Renderer r(unlit(80, 60));
  const Camera cam = frontCamera(6.0);
  using K = RigidShape::Kind;
  // Each shape alone, at a point off the axis: its projected centre shows the rigid colour.
  const Eigen::Vector3d at(0.8, -0.5, 0.0);
  const Eigen::Vector3d px = projectToPixel(cam, 80, 60, at);
  for (const K kind : {K::Sphere, K::Box, K::Capsule, K::Cylinder, K::Mesh}) {
    RigidShape shape;
    shape.kind = kind;
    shape.radius = 0.3;
    shape.halfHeight = 0.2;
    shape.halfExtents = Eigen::Vector3d(0.3, 0.3, 0.3);
    // A triangle around the local origin, a little in front of it: the projected origin lies
    // about three pixels inside its nearest edge.
    shape.vertices = {{-0.5, -0.4, 0.1}, {0.5, -0.4, 0.1}, {0.0, 0.4, 0.1}};
    shape.triangles = {{0, 1, 2}};
    shape.rotation = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY()).toRotationMatrix();
    shape.position = at;
    Snapshot s;
    s.rigidBodies.push_back(shape);
    const Image img = r.render(s, cam);
    EXPECT_EQ(img.at(static_cast<int>(px.x()), static_cast<int>(px.y())), p.rigid)
        << "shape kind " << static_cast<int>(kind);
    EXPECT_EQ(img.at(40, 30), p.background) << "shape kind " << static_cast<int>(kind);
  }
}

TEST_F(RenderTest, GroundIsCheckeredBelowTheHorizonAndSkyAbove) {
  RenderSettings set = unlit(96, 72);
  set.supersample = 1;  // no blending: every pixel is exactly one colour
  Renderer r(set);
  Snapshot s;
  s.ground.enabled = true;
  Camera cam;
  cam.eye = Eigen::Vector3d(0.0, 1.0, 4.0);
  cam.target = Eigen::Vector3d(0.0, 1.0, 0.0);  // level: the horizon is the middle row
  const Image img = r.render(s, cam);
  const Palette p;
  int light = 0, dark = 0;
  for (int x = 0; x < img.width; ++x) {
    EXPECT_EQ(img.at(x, 2), p.background);  // above the horizon
    const Rgb8 c = img.at(x, img.height - 1);  // nearest ground
    light += c == p.groundLight;
    dark += c == p.groundDark;
  }
  EXPECT_EQ(light + dark, img.width);
  EXPECT_GT(light, 0);
  EXPECT_GT(dark, 0);
}

TEST_F(RenderTest, SameInputGivesTheSameBytes) {
  Snapshot s;
  s.meshes.push_back(cube(0.6, Eigen::Vector3d(0.1, 0.4, 0.0), true));
  RigidShape ball;
  ball.radius = 0.2;
  ball.position = Eigen::Vector3d(-0.5, 0.2, 0.2);
  s.rigidBodies.push_back(ball);
  s.ground.enabled = true;
  RenderSettings set;
  set.width = 120;
  set.height = 90;
  const Camera cam = autoCamera(s, 120.0 / 90.0);
  Renderer a(set);
  const Image first = a.render(s, cam);
  const Image again = a.render(s, cam);
  Renderer b(set);
  const Image other = b.render(s, cam);
  EXPECT_EQ(first.rgb, again.rgb);
  EXPECT_EQ(first.rgb, other.rgb);
  const fs::path f1 = dir_ / "a.png", f2 = dir_ / "b.png";
  writePng(f1.string(), first);
  writePng(f2.string(), other);
  std::ifstream i1(f1, std::ios::binary), i2(f2, std::ios::binary);
  const std::string b1((std::istreambuf_iterator<char>(i1)), std::istreambuf_iterator<char>());
  const std::string b2((std::istreambuf_iterator<char>(i2)), std::istreambuf_iterator<char>());
  EXPECT_FALSE(b1.empty());
  EXPECT_EQ(b1, b2);
}

TEST_F(RenderTest, AutomaticFramingKeepsTheSceneAndItsFootprintInView) {
  Snapshot s;
  s.meshes.push_back(cube(0.4, Eigen::Vector3d(0.3, 1.2, -0.2)));  // high above the ground
  s.ground.enabled = true;
  const int w = 160, h = 90;
  const Camera cam = autoCamera(s, double(w) / h);
  validateCamera(cam, "auto");
  const Bounds b = snapshotBounds(s);
  for (int i = 0; i < 16; ++i) {
    Eigen::Vector3d p((i & 1) ? b.max.x() : b.min.x(), (i & 2) ? b.max.y() : b.min.y(),
                      (i & 4) ? b.max.z() : b.min.z());
    if (i & 8) p.y() = s.ground.height;  // the footprint on the ground
    const Eigen::Vector3d px = projectToPixel(cam, w, h, p);
    EXPECT_GT(px.z(), 0.0);
    EXPECT_GE(px.x(), 0.0) << i;
    EXPECT_LE(px.x(), w) << i;
    EXPECT_GE(px.y(), 0.0) << i;
    EXPECT_LE(px.y(), h) << i;
  }
  EXPECT_GT(cam.eye.y(), cam.target.y());  // from above
}

TEST_F(RenderTest, BadCameraAndSettingsAreRefusedByName) {
  Camera c = frontCamera(3.0);
  c.target = c.eye;
  EXPECT_THROW(
      try { validateCamera(c, "output.camera"); } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find("output.camera.target"), std::string::npos);
        throw;
      },
      Error);
  c = frontCamera(3.0);
  c.up = Eigen::Vector3d(0.0, 0.0, 2.0);  // along the view
  try {
    validateCamera(c, "cam");
    ADD_FAILURE() << "up along the view accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("cam.up"), std::string::npos) << e.what();
  }
  c = frontCamera(3.0);
  c.fovDeg = 180.0;
  EXPECT_THROW(validateCamera(c, "cam"), Error);
  RenderSettings s;
  s.width = 0;
  EXPECT_THROW(Renderer{s}, Error);
}

TEST_F(RenderTest, PngRoundTripKeepsSizeAndPixels) {
  Image img(37, 23);  // odd sizes: no row padding assumptions
  std::mt19937 rng(7);
  for (std::uint8_t& b : img.rgb) b = static_cast<std::uint8_t>(rng() & 0xff);
  const fs::path f = dir_ / "noise.png";
  writePng(f.string(), img);
  const Image back = readPng(f.string());
  EXPECT_EQ(back.width, img.width);
  EXPECT_EQ(back.height, img.height);
  EXPECT_EQ(back.rgb, img.rgb);
}

TEST_F(RenderTest, PngErrorsNameTheFile) {
  const std::string missing = (dir_ / "missing.png").string();
  try {
    readPng(missing);
    ADD_FAILURE() << "a missing file was read";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(missing + ": ", 0), 0u) << e.what();
  }
  const fs::path junk = dir_ / "junk.png";
  std::ofstream(junk) << "not a png";
  EXPECT_THROW(readPng(junk.string()), Error);
  const std::string nowhere = (dir_ / "no" / "dir" / "x.png").string();
  try {
    writePng(nowhere, Image(4, 4));
    ADD_FAILURE() << "wrote into a missing folder";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(nowhere + ": ", 0), 0u) << e.what();
  }
}

TEST_F(RenderTest, ContactSheetFramesAreEvenlySpacedAndDistinct) {
  EXPECT_EQ(contactSheetFrames(120, 6), (std::vector<int>{0, 24, 48, 72, 96, 120}));
  EXPECT_EQ(contactSheetFrames(10, 4), (std::vector<int>{0, 3, 7, 10}));  // 10/3 rounds
  EXPECT_EQ(contactSheetFrames(2, 6), (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(contactSheetFrames(7, 1), (std::vector<int>{7}));
  EXPECT_TRUE(contactSheetFrames(7, 0).empty());
}

TEST_F(RenderTest, ContactSheetPlacesEachTileAtItsOrigin) {
  const int w = 20, h = 10, n = 3;
  std::vector<Image> tiles;
  for (int k = 0; k < n; ++k) {
    Image t(w, h, {static_cast<std::uint8_t>(50 * k), 7, 9});
    t.set(k, k, {255, 255, 255});  // a marker, so tiles cannot be confused
    tiles.push_back(t);
  }
  const Rgb8 bg{1, 2, 3};
  const Image sheet = makeContactSheet(tiles, {"t = 0.1 s", "t = 0.2 s", "t = 0.3 s"}, bg,
                                       {200, 200, 200});
  EXPECT_EQ(sheet.width, n * w + (n + 1) * kSheetPadding);
  EXPECT_EQ(sheet.height, h + 2 * kSheetPadding + kSheetCaptionHeight);
  for (int k = 0; k < n; ++k) {
    const std::array<int, 2> o = contactSheetTileOrigin(k, w);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        ASSERT_EQ(sheet.at(o[0] + x, o[1] + y), tiles[static_cast<std::size_t>(k)].at(x, y))
            << "tile " << k << " pixel " << x << "," << y;
    EXPECT_EQ(sheet.at(o[0] - 1, o[1]), bg);  // the padding left of each tile
  }
  // Captions are drawn in the strip under the tiles, and only there.
  int text = 0;
  for (int y = kSheetPadding + h; y < sheet.height; ++y)
    for (int x = 0; x < sheet.width; ++x) text += sheet.at(x, y) == Rgb8{200, 200, 200};
  EXPECT_GT(text, 0);
  EXPECT_THROW(makeContactSheet({}, {}, bg, bg), Error);
  EXPECT_THROW(makeContactSheet({Image(2, 2), Image(3, 2)}, {}, bg, bg), Error);
  EXPECT_THROW(makeContactSheet({Image(2, 2)}, {"a", "b"}, bg, bg), Error);
}

}  // namespace
}  // namespace bf::render

#endif  // BF_HAVE_SCENE
