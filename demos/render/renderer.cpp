#include "render/renderer.h"

#include <GL/osmesa.h>

#include <algorithm>
#include <cfenv>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "bullet_fracture/error.h"
#include "bullet_fracture/types.h"
#include "render/tessellate.h"

#if defined(__SANITIZE_ADDRESS__)
// LeakSanitizer's hook for built-in suppressions, compiled into sanitizer builds only. OSMesa
// keeps the framebuffer records OSMesaMakeCurrent makes (one per buffer size) and a few
// screen-wide objects in lists of its own that it never frees, not even in
// OSMesaDestroyContext, so every program that renders reports them at exit. Only allocations
// whose stack passes through libOSMesa are suppressed; a leak in this project's code is still
// reported. Here rather than in an LSAN_OPTIONS file so that fracture-sim, started by the
// tests as a child process, and any sanitizer build run by hand get it too.
extern "C" const char* __lsan_default_suppressions() { return "leak:libOSMesa.so\n"; }
#endif

namespace bf::render {

namespace {

constexpr int kMaxBuffer = 8192;  // drawing buffer limit per axis, pixels (llvmpipe: 16384)

// Mesa computes with infinities and divides by zero internally (clipping, setup). A caller
// that enabled floating-point traps (the test suite does) would stop inside Mesa, so traps
// are held off while GL runs and the caller's environment, flags included, is restored.
// llvmpipe's worker threads, started with the first context, inherit the held environment.
class FloatTrapsHeld {
 public:
  FloatTrapsHeld() { std::feholdexcept(&saved_); }
  ~FloatTrapsHeld() { std::fesetenv(&saved_); }
  FloatTrapsHeld(const FloatTrapsHeld&) = delete;
  FloatTrapsHeld& operator=(const FloatTrapsHeld&) = delete;

 private:
  std::fenv_t saved_;
};

// One vertex as OpenGL's client arrays read it.
struct Vertex {
  float position[3];
  float normal[3];
  std::uint8_t colour[3];
};

void push(std::vector<Vertex>& out, const Eigen::Vector3f& p, const Eigen::Vector3f& n, Rgb8 c) {
  out.push_back({{p.x(), p.y(), p.z()}, {n.x(), n.y(), n.z()}, {c[0], c[1], c[2]}});
}

// 1, 2 or 5 times a power of ten, metres: the largest such size with at least three squares
// across `radius`.
double checkerSize(double radius) {
  const double base = std::pow(10.0, std::floor(std::log10(radius)));
  double size = base / 10.0;
  for (const double m : {0.1, 0.2, 0.5, 1.0})
    if (radius / (base * m) >= 3.0) size = base * m;
  return size;
}

// The ground's checkerboard: squares on a world-anchored lattice (so they stay put frame to
// frame), covering about eight view radii around the target's foot point.
void groundVertices(const GroundPlane& g, const Camera& c, const Palette& pal,
                    std::vector<Vertex>& out) {
  const Eigen::Vector3d n = g.normal.normalized();
  const Eigen::Vector3d ref =
      std::abs(n.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d e1 = (ref - ref.dot(n) * n).normalized();
  const Eigen::Vector3d e2 = n.cross(e1);
  const Eigen::Vector3d origin = g.height * n;  // the plane's point nearest the world origin
  // Half the view's height at the target: fixed by the camera, so fixed for a whole run.
  const double radius =
      (c.target - c.eye).norm() * std::tan(0.5 * c.fovDeg * kPi / 180.0);
  const double s = checkerSize(radius);
  const int half = static_cast<int>(std::ceil(8.0 * radius / s));
  const Eigen::Vector3d foot = c.target - (n.dot(c.target) - g.height) * n;
  const long i0 = static_cast<long>(std::floor((foot - origin).dot(e1) / s)) - half;
  const long j0 = static_cast<long>(std::floor((foot - origin).dot(e2) / s)) - half;
  const Eigen::Vector3f nf = n.cast<float>();
  for (long i = i0; i < i0 + 2 * half; ++i)
    for (long j = j0; j < j0 + 2 * half; ++j) {
      const Rgb8 col = ((i + j) % 2 == 0) ? pal.groundLight : pal.groundDark;
      auto corner = [&](long a, long b) {
        return (origin + (double(a) * s) * e1 + (double(b) * s) * e2).cast<float>();
      };
      // Counter-clockwise seen from above (e1 x e2 = n).
      const Eigen::Vector3f p00 = corner(i, j), p10 = corner(i + 1, j), p11 = corner(i + 1, j + 1),
                            p01 = corner(i, j + 1);
      for (const Eigen::Vector3f* p : {&p00, &p10, &p11, &p00, &p11, &p01}) push(out, *p, nf, col);
    }
}

void draw(const std::vector<Vertex>& v) {
  if (v.empty()) return;
  glVertexPointer(3, GL_FLOAT, sizeof(Vertex), v.data()->position);
  glNormalPointer(GL_FLOAT, sizeof(Vertex), v.data()->normal);
  glColorPointer(3, GL_UNSIGNED_BYTE, sizeof(Vertex), v.data()->colour);
  glDrawArrays(GL_TRIANGLES, 0, static_cast<GLsizei>(v.size()));
}

void setUpLighting() {
  // Eye space (modelview = identity here): a key light from the upper left of the camera and
  // a weak fill from the right, so no face seen from the camera is left in ambient only. A
  // face squarely facing the camera gets 0.3 + 0.7 * 0.81 + 0.2 * 0.59 = 0.985 of its colour.
  const GLfloat keyDirection[4] = {-0.3f, 0.5f, 0.81f, 0.0f};
  const GLfloat keyDiffuse[4] = {0.7f, 0.7f, 0.7f, 1.0f};
  const GLfloat fillDirection[4] = {0.8f, 0.1f, 0.59f, 0.0f};
  const GLfloat fillDiffuse[4] = {0.2f, 0.2f, 0.2f, 1.0f};
  const GLfloat none[4] = {0.0f, 0.0f, 0.0f, 1.0f};
  const GLfloat ambient[4] = {0.3f, 0.3f, 0.3f, 1.0f};
  glEnable(GL_LIGHTING);
  for (const GLenum light : {GLenum(GL_LIGHT0), GLenum(GL_LIGHT1)}) {
    glEnable(light);
    glLightfv(light, GL_AMBIENT, none);
    glLightfv(light, GL_SPECULAR, none);
  }
  glLightfv(GL_LIGHT0, GL_POSITION, keyDirection);
  glLightfv(GL_LIGHT0, GL_DIFFUSE, keyDiffuse);
  glLightfv(GL_LIGHT1, GL_POSITION, fillDirection);
  glLightfv(GL_LIGHT1, GL_DIFFUSE, fillDiffuse);
  glLightModelfv(GL_LIGHT_MODEL_AMBIENT, ambient);
  glLightModeli(GL_LIGHT_MODEL_TWO_SIDE, GL_TRUE);  // open meshes and crack walls from behind
  glMaterialfv(GL_FRONT_AND_BACK, GL_SPECULAR, none);
  glEnable(GL_COLOR_MATERIAL);
  glColorMaterial(GL_FRONT_AND_BACK, GL_AMBIENT_AND_DIFFUSE);
  glEnable(GL_NORMALIZE);
}

}  // namespace

struct Renderer::Context {
  OSMesaContext gl = nullptr;
  std::vector<unsigned char> buffer;  // RGBA, bottom row first
  int width = 0, height = 0;          // of the buffer, pixels
};

void validateSettings(const RenderSettings& s) {
  if (s.width < 1 || s.width > kMaxBuffer)
    throw Error("render settings: width must lie in [1, 8192] pixels (got " +
                std::to_string(s.width) + ")");
  if (s.height < 1 || s.height > kMaxBuffer)
    throw Error("render settings: height must lie in [1, 8192] pixels (got " +
                std::to_string(s.height) + ")");
  if (s.supersample < 1 || s.supersample > 4)
    throw Error("render settings: supersample must lie in [1, 4] (got " +
                std::to_string(s.supersample) + ")");
}

Renderer::Renderer(const RenderSettings& settings)
    : settings_(settings), context_(std::make_unique<Context>()) {
  validateSettings(settings_);
  samples_ = settings_.supersample;
  while (samples_ > 1 && std::max(settings_.width, settings_.height) * samples_ > kMaxBuffer)
    --samples_;
  context_->width = settings_.width * samples_;
  context_->height = settings_.height * samples_;
  context_->buffer.assign(
      4 * static_cast<std::size_t>(context_->width) * static_cast<std::size_t>(context_->height), 0);
  const FloatTrapsHeld held;
  context_->gl = OSMesaCreateContextExt(OSMESA_RGBA, /*depthBits=*/24, /*stencilBits=*/0,
                                        /*accumBits=*/0, /*sharelist=*/nullptr);
  if (context_->gl == nullptr) throw Error("renderer: OSMesa could not create a context");
}

Renderer::~Renderer() {
  const FloatTrapsHeld held;
  if (context_->gl != nullptr) OSMesaDestroyContext(context_->gl);
}

Image Renderer::render(const Snapshot& snapshot, const Camera& camera) {
  validateCamera(camera, "camera");
  const Palette& pal = settings_.palette;

  // Everything but the ground, tessellated, then coloured.
  TriangleList tris;
  for (const SurfaceMesh& m : snapshot.meshes) appendSurface(m, tris);
  const std::size_t surfaceTriangles = tris.size();
  for (const RigidShape& r : snapshot.rigidBodies) appendRigid(r, tris);
  std::vector<Vertex> objects;
  objects.reserve(tris.positions.size());
  for (std::size_t t = 0; t < tris.size(); ++t) {
    const Rgb8 col = t >= surfaceTriangles ? pal.rigid : tris.crack[t] ? pal.crack : pal.surface;
    for (std::size_t k = 3 * t; k < 3 * t + 3; ++k) push(objects, tris.positions[k], tris.normals[k], col);
  }
  std::vector<Vertex> ground;
  if (snapshot.ground.enabled) groundVertices(snapshot.ground, camera, pal, ground);

  // Clip distances: far beyond everything drawn, near at half the distance to the closest
  // thing that can be in front (objects, or the ground plane under an eye above it).
  const Eigen::Vector3f eye = camera.eye.cast<float>();
  double far = 0.0, closest = std::numeric_limits<double>::infinity();
  for (const std::vector<Vertex>* list : {&objects, &ground})
    for (const Vertex& v : *list) {
      const double d = (Eigen::Vector3f(v.position[0], v.position[1], v.position[2]) - eye).norm();
      far = std::max(far, d);
      if (list == &objects) closest = std::min(closest, d);
    }
  if (snapshot.ground.enabled) {
    const double above = snapshot.ground.normal.normalized().dot(camera.eye) - snapshot.ground.height;
    if (above > 0.0) closest = std::min(closest, above);
  }
  far = std::max(1.01 * far, 1e-6);
  const double near = std::max(1e-5 * far, std::isfinite(closest) ? 0.5 * closest : 1e-3 * far);

  const FloatTrapsHeld held;
  Context& cx = *context_;
  if (OSMesaMakeCurrent(cx.gl, cx.buffer.data(), GL_UNSIGNED_BYTE, cx.width, cx.height) != GL_TRUE)
    throw Error("renderer: OSMesa could not make its context current");
  glViewport(0, 0, cx.width, cx.height);
  glDisable(GL_DITHER);
  glClearColor(pal.background[0] / 255.0f, pal.background[1] / 255.0f, pal.background[2] / 255.0f,
               1.0f);
  glClearDepth(1.0);
  glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LEQUAL);
  glDisable(GL_CULL_FACE);
  glShadeModel(GL_SMOOTH);

  const double aspect = static_cast<double>(settings_.width) / settings_.height;
  const Eigen::Matrix4d proj = projectionMatrix(camera, aspect, near, far);
  const Eigen::Matrix4d view = viewMatrix(camera);
  glMatrixMode(GL_PROJECTION);
  glLoadMatrixd(proj.data());  // Eigen and OpenGL are both column-major
  glMatrixMode(GL_MODELVIEW);
  glLoadIdentity();
  if (settings_.lighting)
    setUpLighting();
  else
    glDisable(GL_LIGHTING);
  glLoadMatrixd(view.data());

  glEnableClientState(GL_VERTEX_ARRAY);
  glEnableClientState(GL_NORMAL_ARRAY);
  glEnableClientState(GL_COLOR_ARRAY);
  // The ground is pushed back in depth so bodies resting exactly on it win.
  glEnable(GL_POLYGON_OFFSET_FILL);
  glPolygonOffset(1.0f, 1.0f);
  draw(ground);
  glDisable(GL_POLYGON_OFFSET_FILL);
  draw(objects);
  glFinish();

  // Box-filter the samples down (rounding to nearest), turning the bottom-up buffer top-down.
  const std::size_t s = static_cast<std::size_t>(samples_);
  const unsigned area = static_cast<unsigned>(s * s);
  const std::size_t w = static_cast<std::size_t>(settings_.width);
  const std::size_t h = static_cast<std::size_t>(settings_.height);
  const std::size_t stride = 4 * static_cast<std::size_t>(cx.width);  // bytes per buffer row
  Image out(settings_.width, settings_.height);
  std::vector<unsigned> sums(3 * w);
  for (std::size_t y = 0; y < h; ++y) {
    std::fill(sums.begin(), sums.end(), 0u);
    for (std::size_t dy = 0; dy < s; ++dy) {
      const unsigned char* row = cx.buffer.data() + ((h - 1 - y) * s + dy) * stride;
      for (std::size_t x = 0; x < w; ++x)
        for (std::size_t dx = 0; dx < s; ++dx) {
          const unsigned char* px = row + 4 * (x * s + dx);
          sums[3 * x] += px[0];
          sums[3 * x + 1] += px[1];
          sums[3 * x + 2] += px[2];
        }
    }
    std::uint8_t* dst = out.rgb.data() + 3 * w * y;
    for (std::size_t i = 0; i < 3 * w; ++i)
      dst[i] = static_cast<std::uint8_t>((sums[i] + area / 2) / area);
  }
  return out;
}

}  // namespace bf::render
