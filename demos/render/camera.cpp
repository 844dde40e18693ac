#include "render/camera.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

#include "bullet_fracture/error.h"
#include "bullet_fracture/types.h"

namespace bf::render {

namespace {


double radians(double deg) { return deg * kPi / 180.0; }

bool finite(const Eigen::Vector3d& v) {
  return std::isfinite(v.x()) && std::isfinite(v.y()) && std::isfinite(v.z());
}

// Right-handed orthonormal camera frame: forward (towards the target), right, true up.
struct Frame {
  Eigen::Vector3d forward, right, up;
};

Frame frameOf(const Camera& c) {
  Frame f;
  f.forward = (c.target - c.eye).normalized();
  f.right = f.forward.cross(c.up).normalized();
  f.up = f.right.cross(f.forward);
  return f;
}

}  // namespace

void validateCamera(const Camera& c, const std::string& key) {
  if (!finite(c.eye)) throw Error(key + ".eye: must be finite");
  if (!finite(c.target)) throw Error(key + ".target: must be finite");
  if (!finite(c.up)) throw Error(key + ".up: must be finite");
  const Eigen::Vector3d d = c.target - c.eye;
  const double scale = std::max({c.eye.norm(), c.target.norm(), 1e-300});
  if (!(d.norm() > 1e-9 * scale)) throw Error(key + ".target: must differ from eye");
  if (!(c.up.norm() > 0.0)) throw Error(key + ".up: must be a non-zero vector");
  // sin of the angle between up and the viewing direction.
  if (!(d.normalized().cross(c.up.normalized()).norm() > 1e-6))
    throw Error(key + ".up: must not be parallel to the viewing direction (target - eye)");
  if (!(c.fovDeg > 0.0 && c.fovDeg < 180.0))
    throw Error(key + ".fov_deg: must lie in (0, 180) degrees (got " + std::to_string(c.fovDeg) +
                ")");
}

Camera autoCamera(const Snapshot& s, double aspect) {
  Bounds b = snapshotBounds(s);
  Eigen::Vector3d up = s.ground.enabled ? s.ground.normal.normalized() : Eigen::Vector3d::UnitY();
  if (!b.empty && s.ground.enabled) {
    // The bounds' eight corners dropped onto the ground: what falls lands in view.
    const Bounds box = b;
    for (int i = 0; i < 8; ++i) {
      const Eigen::Vector3d p((i & 1) ? box.max.x() : box.min.x(),
                              (i & 2) ? box.max.y() : box.min.y(),
                              (i & 4) ? box.max.z() : box.min.z());
      b.add(p - (up.dot(p) - s.ground.height) * up);
    }
  }
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double radius = 1.0;
  if (!b.empty) {
    centre = 0.5 * (b.min + b.max);
    radius = 0.5 * (b.max - b.min).norm();
    if (!(radius > 0.0)) radius = 1.0;  // a single point
  }
  // Horizontal reference directions perpendicular to up: e1 ~ x, e2 ~ z for up = y.
  const Eigen::Vector3d ref = std::abs(up.x()) < 0.9 ? Eigen::Vector3d::UnitX()
                                                     : Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d e1 = (ref - ref.dot(up) * up).normalized();
  const Eigen::Vector3d e2 = e1.cross(up);
  const double az = radians(30.0), el = radians(25.0);
  const Eigen::Vector3d dir =
      std::cos(el) * (std::sin(az) * e1 + std::cos(az) * e2) + std::sin(el) * up;
  Camera c;
  c.fovDeg = 40.0;
  c.up = up;
  c.target = centre;
  const double halfV = 0.5 * radians(c.fovDeg);
  const double halfH = std::atan(aspect * std::tan(halfV));
  const double half = std::min(halfV, halfH);
  c.eye = centre + dir * (1.02 * radius / std::sin(half));
  return c;
}

Eigen::Matrix4d viewMatrix(const Camera& c) {
  const Frame f = frameOf(c);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<1, 3>(0, 0) = f.right.transpose();
  m.block<1, 3>(1, 0) = f.up.transpose();
  m.block<1, 3>(2, 0) = -f.forward.transpose();
  m(0, 3) = -f.right.dot(c.eye);
  m(1, 3) = -f.up.dot(c.eye);
  m(2, 3) = f.forward.dot(c.eye);
  return m;
}

Eigen::Matrix4d projectionMatrix(const Camera& c, double aspect, double near, double far) {
  const double t = 1.0 / std::tan(0.5 * radians(c.fovDeg));
  Eigen::Matrix4d p = Eigen::Matrix4d::Zero();
  p(0, 0) = t / aspect;
  p(1, 1) = t;
  p(2, 2) = (far + near) / (near - far);
  p(2, 3) = 2.0 * far * near / (near - far);
  p(3, 2) = -1.0;
  return p;
}

Eigen::Vector3d projectToPixel(const Camera& c, int width, int height, const Eigen::Vector3d& p) {
  const Frame f = frameOf(c);
  const Eigen::Vector3d d = p - c.eye;
  const double z = d.dot(f.forward);
  const double t = std::tan(0.5 * radians(c.fovDeg));
  const double aspect = static_cast<double>(width) / height;
  // Normalised device coordinates in [-1, 1] across the image.
  const double nx = d.dot(f.right) / (z * t * aspect);
  const double ny = d.dot(f.up) / (z * t);
  return {0.5 * (nx + 1.0) * width, 0.5 * (1.0 - ny) * height, z};
}

}  // namespace bf::render
