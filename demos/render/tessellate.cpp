#include "render/tessellate.h"

#include <cmath>

#include <Eigen/Geometry>

#include "bullet_fracture/types.h"

namespace bf::render {

namespace {


// A point of a profile revolved around the local y axis: radius, height, and the normal's
// radial and y components.
struct ProfilePoint {
  double r, y, nr, ny;
};

void pushTriangle(TriangleList& out, const Eigen::Vector3d (&p)[3], const Eigen::Vector3d (&n)[3]) {
  for (int k = 0; k < 3; ++k) {
    out.positions.push_back(p[k].cast<float>());
    out.normals.push_back(n[k].cast<float>());
  }
  out.crack.push_back(0);
}

// A triangle with per-vertex normals, wound counter-clockwise around the mean normal (so
// OpenGL's front face is the outside); zero-area triangles are dropped.
void pushOriented(TriangleList& out, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                  const Eigen::Vector3d& c, const Eigen::Vector3d& na, const Eigen::Vector3d& nb,
                  const Eigen::Vector3d& nc) {
  const Eigen::Vector3d cross = (b - a).cross(c - a);
  if (!(cross.squaredNorm() > 0.0)) return;
  if (cross.dot(na + nb + nc) >= 0.0)
    pushTriangle(out, {a, b, c}, {na, nb, nc});
  else
    pushTriangle(out, {a, c, b}, {na, nc, nb});
}

// Revolves the profile (ordered along the surface) around local y, kRoundSegments around.
void lathe(const std::vector<ProfilePoint>& profile, const RigidShape& r, TriangleList& out) {
  const int n = kRoundSegments;
  auto point = [&](const ProfilePoint& q, int j, Eigen::Vector3d& p, Eigen::Vector3d& nrm) {
    const double phi = 2.0 * kPi * j / n;
    const double c = std::cos(phi), s = std::sin(phi);
    p = r.rotation * Eigen::Vector3d(q.r * c, q.y, q.r * s) + r.position;
    nrm = r.rotation * Eigen::Vector3d(q.nr * c, q.ny, q.nr * s);
  };
  for (std::size_t i = 0; i + 1 < profile.size(); ++i) {
    const ProfilePoint& q0 = profile[i];
    const ProfilePoint& q1 = profile[i + 1];
    if (q0.r == q1.r && q0.y == q1.y) continue;  // a crease: same point, new normal
    for (int j = 0; j < n; ++j) {
      Eigen::Vector3d p00, p01, p10, p11, n00, n01, n10, n11;
      point(q0, j, p00, n00);
      point(q0, j + 1, p01, n01);
      point(q1, j, p10, n10);
      point(q1, j + 1, p11, n11);
      pushOriented(out, p00, p10, p11, n00, n10, n11);
      pushOriented(out, p00, p11, p01, n00, n11, n01);
    }
  }
}

// A quarter circle of radius `radius` centred at height yc, from the pole (top = +1 or -1)
// to the equator, as profile points.
void cap(double radius, double yc, int top, std::vector<ProfilePoint>& out) {
  const int m = kRoundSegments / 4;
  for (int k = 0; k <= m; ++k) {
    const int kk = top > 0 ? k : m - k;
    const double a = 0.5 * kPi * kk / m;  // 0 at the pole
    out.push_back({radius * std::sin(a), yc + top * radius * std::cos(a), std::sin(a),
                   top * std::cos(a)});
  }
}

void flatFace(TriangleList& out, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
              const Eigen::Vector3d& c, const Eigen::Vector3d& outward) {
  pushOriented(out, a, b, c, outward, outward, outward);
}

}  // namespace

void appendSurface(const SurfaceMesh& m, TriangleList& out) {
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    Eigen::Vector3d p[3];
    for (int k = 0; k < 3; ++k) p[k] = m.positions[static_cast<std::size_t>(m.triangles[t][k])];
    Eigen::Vector3d n = (p[1] - p[0]).cross(p[2] - p[0]);
    const double len = n.norm();
    n = len > 0.0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::Zero();
    pushTriangle(out, p, {n, n, n});
    out.crack.back() = m.crack.empty() ? 0 : m.crack[t];
  }
}

void appendRigid(const RigidShape& r, TriangleList& out) {
  using K = RigidShape::Kind;
  std::vector<ProfilePoint> profile;
  switch (r.kind) {
    case K::Sphere:
      cap(r.radius, 0.0, +1, profile);
      cap(r.radius, 0.0, -1, profile);
      lathe(profile, r, out);
      return;
    case K::Capsule:
      cap(r.radius, r.halfHeight, +1, profile);
      cap(r.radius, -r.halfHeight, -1, profile);
      lathe(profile, r, out);
      return;
    case K::Cylinder: {
      const double R = r.radius, h = r.halfHeight;
      profile = {{0, h, 0, 1}, {R, h, 0, 1}, {R, h, 1, 0}, {R, -h, 1, 0}, {R, -h, 0, -1},
                 {0, -h, 0, -1}};
      lathe(profile, r, out);
      return;
    }
    case K::Box: {
      const Eigen::Vector3d& h = r.halfExtents;
      for (int axis = 0; axis < 3; ++axis)
        for (int side = -1; side <= 1; side += 2) {
          const int u = (axis + 1) % 3, v = (axis + 2) % 3;
          Eigen::Vector3d corner[4];
          for (int k = 0; k < 4; ++k) {
            Eigen::Vector3d q;
            q[axis] = side * h[axis];
            q[u] = (k == 1 || k == 2) ? h[u] : -h[u];
            q[v] = (k >= 2) ? h[v] : -h[v];
            corner[k] = r.rotation * q + r.position;
          }
          Eigen::Vector3d nrm = Eigen::Vector3d::Zero();
          nrm[axis] = side;
          nrm = r.rotation * nrm;
          flatFace(out, corner[0], corner[1], corner[2], nrm);
          flatFace(out, corner[0], corner[2], corner[3], nrm);
        }
      return;
    }
    case K::Mesh:
      for (const std::array<int, 3>& t : r.triangles) {
        Eigen::Vector3d p[3];
        for (int k = 0; k < 3; ++k)
          p[k] = r.rotation * r.vertices[static_cast<std::size_t>(t[k])] + r.position;
        const Eigen::Vector3d c = (p[1] - p[0]).cross(p[2] - p[0]);
        if (!(c.squaredNorm() > 0.0)) continue;
        const Eigen::Vector3d n = c.normalized();
        pushTriangle(out, p, {n, n, n});
      }
      return;
  }
}

}  // namespace bf::render
