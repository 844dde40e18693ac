#include "shard_builder.h"

#include <algorithm>
#include <cmath>

#include <Eigen/SVD>

#include <BulletCollision/CollisionShapes/btCompoundShape.h>
#include <BulletCollision/CollisionShapes/btConvexHullShape.h>

#include "bullet_fracture/geometry/convex_polytope.h"
#include "bullet_fracture/geometry/mass_properties.h"
#include "bullet_math.h"

BF_BULLET_BEGIN

namespace {

// Volume of a convex polytope with face loops (a fan of tetrahedra from its first vertex).
double polytopeVolume(const bf::geometry::ConvexPolytope& h) {
  const bf::Vec3 o = h.vertices.front();
  double v = 0.0;
  for (int f = 0; f < h.faceCount(); ++f) {
    const int b = h.faceStart[f], e = h.faceStart[f + 1];
    const bf::Vec3 a = h.vertices[h.faceVertices[b]];
    for (int k = b + 1; k + 1 < e; ++k)
      v += (a - o).dot((h.vertices[h.faceVertices[k]] - o).cross(h.vertices[h.faceVertices[k + 1]] - o));
  }
  return v / 6.0;
}

std::unique_ptr<btConvexHullShape> hullShape(const std::vector<bf::Vec3>& points, double margin) {
  const bf::geometry::ConvexPolytope h = bf::geometry::convexHull(points);
  auto shape = std::make_unique<btConvexHullShape>();
  for (const bf::Vec3& p : h.vertices) shape->addPoint(toBullet(p), false);
  // The margin first: the cached local box is the hull grown by the margin at the time it is
  // computed (Bullet's default 4 cm until set), so a 2 cm shard once had a 10 cm box, which
  // Bullet's broadphase and the coupling's queries then used.
  shape->setMargin(btScalar(margin));
  shape->recalcLocalAabb();
  return shape;
}

}  // namespace

std::unique_ptr<RigidShard> buildShard(const bf::ExtractedPiece& piece, const ShardDef& def,
                                       double friction, double restitution,
                                       btDiscreteDynamicsWorld* world, ShardState* stateOut) {
  ShardState st;
  st.mass = piece.mass.sum();  // rho times rest volume per corner
  st.centerOfMass = piece.positions * piece.mass / st.mass;
  // The body's shape is the piece as it is now, if every tet still has a healthy volume: the
  // rigid body then takes the rigid part of the piece's motion and the exact room it fills,
  // so it neither gains energy nor overlaps its neighbours. (A piece squeezed at impact and
  // replaced by its larger rest shape would overlap them, and the contact would throw it off
  // with energy it never had.) A fragment flattened or inverted when it leaves (a current tet
  // below a quarter of its rest volume) takes its rest shape instead, placed rigidly where the
  // piece is by the best-fit rotation (Kabsch) of the rest nodes onto the current ones,
  // weighted by mass.
  double restVolume = 0.0, currentVolume = 0.0;
  bool healthy = true;
  for (const bf::Tet& t : piece.tets) {
    const auto vol = [&t](const bf::Points& x) {
      const bf::Vec3 a = x.col(t[0]);
      return (bf::Vec3(x.col(t[1])) - a).dot((bf::Vec3(x.col(t[2])) - a).cross(bf::Vec3(x.col(t[3])) - a)) / 6.0;
    };
    const double v0 = std::abs(vol(piece.restPositions)), v = vol(piece.positions) * (vol(piece.restPositions) < 0.0 ? -1.0 : 1.0);
    restVolume += v0;
    currentVolume += v;
    healthy = healthy && v >= 0.25 * v0;
  }
  const bf::Points& source = healthy ? piece.positions : piece.restPositions;
  const bf::Vec3 sourceCom = source * piece.mass / st.mass;
  bf::Mat3 place = bf::Mat3::Identity();
  if (!healthy) {
    bf::Mat3 cross = bf::Mat3::Zero();
    for (Eigen::Index i = 0; i < piece.positions.cols(); ++i)
      cross += piece.mass[i] * (bf::Vec3(source.col(i)) - sourceCom) *
               (bf::Vec3(piece.positions.col(i)) - st.centerOfMass).transpose();
    Eigen::JacobiSVD<bf::Mat3> svd(cross, Eigen::ComputeFullU | Eigen::ComputeFullV);
    bf::Mat3 fix = bf::Mat3::Identity();
    fix(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0.0 ? -1.0 : 1.0;
    place = svd.matrixV() * fix * svd.matrixU().transpose();
  }
  st.currentShape = healthy;
  // The inertia of the lumped node masses the FEM integrated, not of the solid tets: with the
  // piece's angular momentum L kept exactly, the rigid kinetic energy L^T I^-1 L / 2 is then at
  // most the piece's own (the rigid part of its motion). The solid's inertia is smaller (a
  // single tet's is a fifth of its corners'), and would turn L into more energy than the
  // piece had: a shattering that hands hundreds of shards to Bullet doubled its energy so.
  bf::Mat3 lumped = bf::Mat3::Zero();
  for (Eigen::Index i = 0; i < source.cols(); ++i) {
    const bf::Vec3 r = bf::Vec3(source.col(i)) - sourceCom;
    lumped += piece.mass[i] * (r.squaredNorm() * bf::Mat3::Identity() - r * r.transpose());
  }
  const bf::geometry::PrincipalAxes axes = bf::geometry::principalAxes(lumped);
  // A sliver's smallest moment can be tiny: a floor keeps Bullet from spinning it wildly.
  const bf::Vec3 moments = axes.moments.cwiseMax(1e-2 * axes.moments.maxCoeff());
  const bf::Mat3 frame = place * axes.rotation;  // body axes in the world
  st.frame = frame;
  st.inertia = frame * moments.asDiagonal() * frame.transpose();
  // Momentum from the lumped node masses, the same the FEM integrated: the rigid body carries
  // exactly the piece's linear and angular momentum.
  bf::Vec3 p = bf::Vec3::Zero(), l = bf::Vec3::Zero();
  for (Eigen::Index i = 0; i < piece.positions.cols(); ++i) {
    const bf::Vec3 v = piece.velocities.col(i);
    p += piece.mass[i] * v;
    l += piece.mass[i] * (bf::Vec3(piece.positions.col(i)) - st.centerOfMass).cross(v);
  }
  st.velocity = p / st.mass;
  st.angularVelocity = frame * (frame.transpose() * l).cwiseQuotient(moments);

  // Shape, in the body frame (centre of mass, principal axes): the current or the rest shape.
  std::vector<bf::Vec3> local(static_cast<std::size_t>(piece.positions.cols()));
  for (Eigen::Index i = 0; i < piece.positions.cols(); ++i)
    local[static_cast<std::size_t>(i)] =
        axes.rotation.transpose() * (bf::Vec3(source.col(i)) - sourceCom);
  std::vector<std::unique_ptr<btCollisionShape>> shapes;
  const bf::geometry::ConvexPolytope hull = bf::geometry::convexHull(local);
  const double hullVolume = polytopeVolume(hull);
  st.compound = (healthy ? currentVolume : restVolume) < def.convexity * hullVolume && piece.tets.size() > 1;
  if (!st.compound) {
    shapes.push_back(hullShape(local, def.collisionMargin));
  } else {
    // Convex parts: runs of elements grown through shared nodes, tetsPerPart at a time.
    auto compound = std::make_unique<btCompoundShape>();
    const std::size_t ne = piece.tets.size();
    std::vector<std::vector<std::int32_t>> incident(local.size());
    for (std::size_t e = 0; e < ne; ++e)
      for (std::int32_t v : piece.tets[e]) incident[static_cast<std::size_t>(v)].push_back(static_cast<std::int32_t>(e));
    std::vector<std::uint8_t> used(ne, 0);
    for (std::size_t seed = 0; seed < ne; ++seed) {
      if (used[seed]) continue;
      std::vector<std::int32_t> part{static_cast<std::int32_t>(seed)};
      used[seed] = 1;
      for (std::size_t h = 0; h < part.size() && part.size() < static_cast<std::size_t>(def.tetsPerPart); ++h)
        for (std::int32_t v : piece.tets[static_cast<std::size_t>(part[h])])
          for (std::int32_t f : incident[static_cast<std::size_t>(v)])
            if (!used[static_cast<std::size_t>(f)] && part.size() < static_cast<std::size_t>(def.tetsPerPart)) {
              used[static_cast<std::size_t>(f)] = 1;
              part.push_back(f);
            }
      std::vector<bf::Vec3> pts;
      for (std::int32_t e : part)
        for (std::int32_t v : piece.tets[static_cast<std::size_t>(e)]) pts.push_back(local[static_cast<std::size_t>(v)]);
      shapes.push_back(hullShape(pts, def.collisionMargin));
      compound->addChildShape(btTransform::getIdentity(), shapes.back().get());
    }
    shapes.push_back(std::move(compound));
  }

  btTransform start(toBullet(frame), toBullet(st.centerOfMass));
  auto motion = std::make_unique<btDefaultMotionState>(start);
  btRigidBody::btRigidBodyConstructionInfo info(btScalar(st.mass), motion.get(), shapes.back().get(),
                                                toBullet(moments));
  info.m_friction = btScalar(friction);
  info.m_restitution = btScalar(restitution);
  info.m_linearDamping = btScalar(def.linearDamping);
  info.m_angularDamping = btScalar(def.angularDamping);
  info.m_linearSleepingThreshold = btScalar(def.linearSleepingThreshold);
  info.m_angularSleepingThreshold = btScalar(def.angularSleepingThreshold);
  auto body = std::make_unique<btRigidBody>(info);
  body->setLinearVelocity(toBullet(st.velocity));
  body->setAngularVelocity(toBullet(st.angularVelocity));

  ShardSurface surface;
  for (const bf::Vec3& v : local) surface.vertices.push_back(toBullet(v));
  for (std::size_t f = 0; f < piece.surface.size(); ++f) {
    for (std::int32_t v : piece.surface[f]) surface.indices.push_back(v);
    surface.crack.push_back(piece.surfaceIsCrack[f]);
  }
  if (stateOut != nullptr) *stateOut = st;
  return std::make_unique<RigidShard>(std::move(body), std::move(motion), std::move(shapes),
                                      std::move(surface), world);
}

BF_BULLET_END
