#include "scene/run.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>

#include <Eigen/Geometry>
#include <btBulletDynamicsCommon.h>

#include "bullet_fracture/bullet/fracture_system.h"
#include "bullet_fracture/error.h"
#include "bullet_fracture/hash.h"
#include "bullet_fracture/io/mesh_readers.h"
#include "bullet_fracture/io/mesh_writers.h"
#include "scene/hollow_mesh.h"
#include "scene/mesh_cache.h"
#include "scene/pictures.h"

namespace bf::scene {

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void makeDirectory(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw Error(dir + ": cannot create directory: " + ec.message());
}

// isfinite per value: Eigen's allFinite() computes x - x, which would raise FE_INVALID on an
// infinity (the tests trap it) before the check could report it.
bool finite(const Points& p) {
  const double* d = p.data();
  for (Eigen::Index i = 0; i < p.size(); ++i)
    if (!std::isfinite(d[i])) return false;
  return true;
}

bool worldFinite(const World& w) {
  for (const auto& b : w.bodies())
    if (!finite(b->nodes().positions) || !finite(b->nodes().velocities)) return false;
  return true;
}

json number(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

// A count, or null when unknown (negative).
json count(int n) { return n >= 0 ? json(n) : json(nullptr); }

json vec(const Vec3& v) { return json::array({number(v.x()), number(v.y()), number(v.z())}); }

std::string frameFile(const std::string& body, int frame, const char* ext) {
  char digits[16];
  std::snprintf(digits, sizeof digits, "%05d", frame);
  return body + "_" + digits + ext;
}

// The material library every OBJ of a run refers to (written once per output folder).
constexpr const char* kMtlFile = "fracture.mtl";

// One body's output for one frame; returns the .vtu file name (empty if none).
std::string writeFrame(const FemBody& b, const OutputDef& out, const std::string& dir, int frame) {
  const Points& x = b.nodes().positions;
  const std::vector<std::uint8_t>& crack = b.surfaceIsCrack();
  if (out.obj) io::writeObj((fs::path(dir) / frameFile(b.name(), frame, ".obj")).string(), x,
                            b.surface(), b.name(), &crack, kMtlFile);
  if (out.ply)
    io::writePly((fs::path(dir) / frameFile(b.name(), frame, ".ply")).string(), x, b.surface(),
                 &crack);
  if (!out.vtu) return {};
  const ElementFields f = b.elementFields();
  // Piece id and the number of crack faces each element owns: lets ParaView colour shards and
  // find the crack front without the surface files.
  const std::vector<std::int32_t>& pieceOf = b.pieceOf();
  std::vector<double> crackFaces(pieceOf.size(), 0.0);
  const std::vector<std::int32_t>& owner = b.surfaceElement();
  for (std::size_t t = 0; t < owner.size(); ++t)
    if (crack[t] != 0) crackFaces[static_cast<std::size_t>(owner[t])] += 1.0;
  const Points& v = b.nodes().velocities;
  std::vector<io::Field> cells = {
      {"principal_stress", 3,
       std::vector<double>(f.principalStress.data(),
                           f.principalStress.data() + f.principalStress.size())},
      {"strain_energy_density", 1,
       std::vector<double>(f.energyDensity.data(), f.energyDensity.data() + f.energyDensity.size())},
      {"quality", 1, std::vector<double>(f.quality.data(), f.quality.data() + f.quality.size())},
      {"piece", 1, std::vector<double>(pieceOf.begin(), pieceOf.end())},
      {"crack_faces", 1, std::move(crackFaces)}};
  if (b.isPlastic())
    cells.push_back({"plastic_strain", 1,
                     std::vector<double>(f.plasticStrain.data(),
                                         f.plasticStrain.data() + f.plasticStrain.size())});
  std::vector<io::Field> points = {
      {"velocity", 3, std::vector<double>(v.data(), v.data() + v.size())}};
  const std::string name = frameFile(b.name(), frame, ".vtu");
  io::writeVtu((fs::path(dir) / name).string(), x, b.rest().tets, cells, points);
  return name;
}

// Final numbers; a NaN state skips everything that would do arithmetic on it (the SVDs of
// elasticEnergy() and friends on NaN input are not worth the risk).
// Piece sizes and masses only, from rest data: what is known after a NaN. Masses are summed
// node by node in index order, as FemBody::pieces() does.
std::vector<PieceInfo> piecesWithoutMotion(const FemBody& b) {
  std::vector<PieceInfo> out(static_cast<std::size_t>(b.pieceCount()));
  const std::vector<std::int32_t>& pieceOf = b.pieceOf();
  std::vector<std::int32_t> nodePiece(static_cast<std::size_t>(b.nodeCount()), -1);
  for (std::size_t e = 0; e < pieceOf.size(); ++e) {
    ++out[static_cast<std::size_t>(pieceOf[e])].tets;
    for (const auto v : b.rest().tets[e]) nodePiece[static_cast<std::size_t>(v)] = pieceOf[e];
  }
  for (std::size_t v = 0; v < nodePiece.size(); ++v)
    if (nodePiece[v] >= 0)
      out[static_cast<std::size_t>(nodePiece[v])].mass += b.nodes().mass[static_cast<Eigen::Index>(v)];
  for (PieceInfo& p : out) p.centroid = p.velocity = Vec3::Constant(kNaN);
  return out;
}

void finalState(const World& w, bool healthy, RunSummary& s) {
  s.contactPasses = w.contactStats().passes;
  s.contactPairsTested = w.contactStats().pairsTested;
  s.contactPairs = w.contactStats().contacts;
  s.piecesFinal = 0;
  s.fractureEvents = s.elementsSplit = s.fracturePasses = 0;
  s.pieces.clear();
  s.nodesFinal = s.tetsFinal = s.invertedTetsFinal = 0;
  s.massFinal = 0.0;
  s.linearMomentumFinal.setZero();
  s.kineticEnergyFinal = s.elasticEnergyFinal = 0.0;
  s.minQualityFinal = std::numeric_limits<double>::infinity();
  s.lowestPointFinal = std::numeric_limits<double>::infinity();
  s.bodies.clear();
  for (const auto& bp : w.bodies()) {
    const FemBody& b = *bp;
    BodySummary bs;
    bs.name = b.name();
    bs.nodes = b.nodeCount();
    bs.tets = b.elementCount();
    bs.mass = b.totalMass();
    s.nodesFinal += bs.nodes;
    s.tetsFinal += bs.tets;
    s.massFinal += bs.mass;
    if (healthy) {
      const Vec3 p = b.linearMomentum();
      // A body handed to Bullet whole is left empty: no mass, nothing to average.
      bs.centroid = b.centerOfMass();
      bs.velocity = bs.mass > 0.0 ? Vec3(p / bs.mass) : Vec3::Zero();
      bs.minQuality = b.minQuality();
      bs.inverted = b.invertedCount();
      s.linearMomentumFinal += p;
      s.kineticEnergyFinal += b.kineticEnergy();
      s.elasticEnergyFinal += b.elasticEnergy();
      s.minQualityFinal = std::min(s.minQualityFinal, bs.minQuality);
      s.invertedTetsFinal += bs.inverted;
      if (b.nodeCount() > 0) s.lowestPointFinal = std::min(s.lowestPointFinal, b.nodes().positions.row(1).minCoeff());
    } else {
      bs.centroid = bs.velocity = Vec3::Constant(kNaN);
      bs.minQuality = kNaN;
      bs.inverted = -1;  // unknown
    }
    const FractureStats& st = b.fractureStats();
    bs.pieces = b.pieceCount();
    bs.fractureEvents = st.events;
    bs.elementsSplit = st.elementsSplit;
    bs.fracturePasses = st.passes;
    bs.fractureRejected = st.rejected;
    bs.fractureCandidates = st.candidates;
    bs.plastic = b.isPlastic();
    bs.plasticStrainMax = b.maxPlasticStrain();
    bs.plasticFlows = b.plasticFlows();
    s.piecesFinal += bs.pieces;
    s.fractureEvents += st.events;
    s.elementsSplit += st.elementsSplit;
    s.fracturePasses += st.passes;
    for (const PieceInfo& p : healthy ? b.pieces() : piecesWithoutMotion(b))
      s.pieces.push_back({b.name(), p.tets, p.mass, p.centroid, p.velocity, p.restCentroid});
    s.bodies.push_back(bs);
  }
  if (!healthy) {
    s.linearMomentumFinal = Vec3::Constant(kNaN);
    s.kineticEnergyFinal = s.elasticEnergyFinal = s.minQualityFinal = s.lowestPointFinal = kNaN;
    s.invertedTetsFinal = -1;
  }
  s.steps = w.substepCount();
  s.simTime = w.time();
  s.stateHash = stateHash(w);
}

void writeSummary(const std::string& path, const json& j) {
  std::ofstream out(path);
  out << j.dump(2) << '\n';
  out.close();
  if (!out) throw Error(path + ": cannot write summary");
}

// "\rframe 12/120  t = 0.200 s  ETA 3.1 s" on a terminal; nothing when piped or logged.
class Progress {
 public:
  explicit Progress(bool wanted) : on_(wanted && isatty(STDERR_FILENO) == 1) {}
  void update(int frame, int frames, double simTime, double elapsed) const {
    if (!on_) return;
    const double eta = frame > 0 ? elapsed / frame * (frames - frame) : 0.0;
    std::fprintf(stderr, "\rframe %d/%d  t = %.3f s  ETA %.1f s   ", frame, frames, simTime, eta);
    std::fflush(stderr);
  }
  void finish() const {
    if (on_) std::fputc('\n', stderr);
  }

 private:
  bool on_;
};

Vec3 toVec(const btVector3& v) { return Vec3(double(v.x()), double(v.y()), double(v.z())); }

void placeFrom(const btTransform& t, Mat3& rotation, Vec3& position) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) rotation(r, c) = double(t.getBasis()[r][c]);
  position = toVec(t.getOrigin());
}
btVector3 toBt(const Vec3& v) { return btVector3(btScalar(v.x()), btScalar(v.y()), btScalar(v.z())); }

// The scene's bullet.shards overrides onto the system's shard settings (unset keys keep
// ShardDef's defaults; FractureSystem validates the result again).
void applyShardSettings(const ShardSettings& in, bf::bullet::ShardDef& out) {
  if (in.enabled) out.enabled = *in.enabled;
  if (in.maxTets) out.maxTets = *in.maxTets;
  if (in.settleEnergy) out.settleEnergy = *in.settleEnergy;
  if (in.settleTime) out.settleTime = *in.settleTime;
  if (in.convexity) out.convexity = *in.convexity;
  if (in.tetsPerPart) out.tetsPerPart = *in.tetsPerPart;
  if (in.collisionMargin) out.collisionMargin = *in.collisionMargin;
  if (in.linearDamping) out.linearDamping = *in.linearDamping;
  if (in.angularDamping) out.angularDamping = *in.angularDamping;
  if (in.linearSleepingThreshold) out.linearSleepingThreshold = *in.linearSleepingThreshold;
  if (in.angularSleepingThreshold) out.angularSleepingThreshold = *in.angularSleepingThreshold;
  if (in.sleepSpeed) out.sleepSpeed = *in.sleepSpeed;
  if (in.sleepTime) out.sleepTime = *in.sleepTime;
}

// The scene's bullet.contact overrides onto the coupling's settings (as applyShardSettings).
void applyCouplingSettings(const CouplingSettings& in, bf::bullet::ContactDef& out) {
  if (in.stiffness) out.stiffness = *in.stiffness;
  if (in.kineticRatio) out.kineticRatio = *in.kineticRatio;
  if (in.margin) out.margin = *in.margin;
  if (in.lookAhead) out.lookAhead = *in.lookAhead;
  if (in.speculative) out.speculative = *in.speculative;
  if (in.maxPushVelocity) out.maxPushVelocity = *in.maxPushVelocity;
  if (in.supportDamping) out.supportDamping = *in.supportDamping;
}

// A scene with rigid bodies: a double-precision Bullet world, the scene's rigid bodies and
// ground plane in it, and a FractureSystem holding the FEM bodies. Members are destroyed in
// reverse order: the system first (it must go before the world), the rigid bodies (removed from
// the world in the destructor) and their shapes, then the world.
class BulletScene {
 public:
  BulletScene(const SceneDef& scene, const std::string& meshCache) : scene_(scene) {
    world_.setGravity(toBt(scene.world.gravity));
    if (scene.world.ground.enabled) {
      const GroundDef& g = scene.world.ground;
      auto shape = std::make_unique<btStaticPlaneShape>(toBt(g.normal), btScalar(g.height));
      // Restitution 1: a product with each body's own, so the body's setting decides.
      ground_ = add(std::move(shape), 0.0, btTransform::getIdentity(), g.friction, 1.0);
    }
    for (const RigidBodyDef& r : scene.rigidBodies) {
      btTransform t;
      t.setOrigin(toBt(r.position));
      const Mat3& m = r.rotation;
      t.setBasis(btMatrix3x3(btScalar(m(0, 0)), btScalar(m(0, 1)), btScalar(m(0, 2)),
                             btScalar(m(1, 0)), btScalar(m(1, 1)), btScalar(m(1, 2)),
                             btScalar(m(2, 0)), btScalar(m(2, 1)), btScalar(m(2, 2))));
      btRigidBody* b = add(makeShape(r.shape), r.mass, t, r.friction, r.restitution);
      if (r.mass > 0.0) {
        b->setLinearVelocity(toBt(r.velocity));
        b->setAngularVelocity(toBt(r.angularVelocity));
        b->setActivationState(DISABLE_DEACTIVATION);  // FEM contact forces do not wake bodies
      }
      sceneBodies_.push_back(b);
    }
    for (const JointDef& j : scene.joints) addJoint(j);
    bf::bullet::FractureSystemDef def = bf::bullet::defaultFractureSystemDef();
    def.integrator = scene.world.integrator;
    def.guardSingularValue = scene.world.guardSingularValue;
    def.femContact = scene.world.contact;
    def.threads = scene.world.threads;
    applyShardSettings(scene.shards, def.shards);
    applyCouplingSettings(scene.coupling, def.contact);
    if (scene.resting.enabled) def.resting.enabled = *scene.resting.enabled;
    if (scene.resting.rollingFriction) def.resting.rollingFriction = *scene.resting.rollingFriction;
    if (scene.multipointPlanes) def.multipointPlanes = *scene.multipointPlanes;
    if (scene.multipointConvex) def.multipointConvex = *scene.multipointConvex;
    system_ = std::make_unique<bf::bullet::FractureSystem>(world_, def);
    for (std::size_t i = 0; i < scene.bodies.size(); ++i) {
      const SceneBody& b = scene.bodies[i];
      const std::string source = b.mesh.kind == MeshSource::Kind::Box
                                     ? "bodies[" + std::to_string(i) + "].mesh.box"
                                     : b.mesh.path;
      bf::bullet::FractureBodyDef fd = bf::bullet::defaultFractureBodyDef();
      fd.body = b.def;
      fd.friction = b.friction;
      fd.restitution = b.restitution;
      system_->addBody(loadMesh(b.mesh, meshCache), fd, source);
    }
  }
  ~BulletScene() {
    system_.reset();
    for (auto& j : joints_) world_.removeConstraint(j.get());
    for (auto& b : bodies_)
      if (b->isInWorld()) world_.removeRigidBody(b.get());
  }
  BulletScene(const BulletScene&) = delete;
  BulletScene& operator=(const BulletScene&) = delete;

  // The scene's rigid bodies (shapes from `local`, in scene order, placed where Bullet has
  // them) and the shards the system owns (their surfaces, crack faces flagged) for a picture.
  void addToSnapshot(const std::vector<render::RigidShape>& local, render::Snapshot& s) const {
    for (std::size_t i = 0; i < sceneBodies_.size(); ++i) {
      render::RigidShape r = local[i];
      placeFrom(sceneBodies_[i]->getWorldTransform(), r.rotation, r.position);
      s.rigidBodies.push_back(std::move(r));
    }
    // Each joint as a thin rod from the pivot to the joined bodies' centres (a wrecking
    // ball's cable), for the pictures only.
    for (const JointDraw& j : jointDraws_) {
      const btRigidBody& a = *sceneBodies_[static_cast<std::size_t>(j.body)];
      const Vec3 pivot = toVec(a.getCenterOfMassTransform() * j.pivotInA);
      addRod(pivot, toVec(a.getCenterOfMassPosition()), s);
      if (j.other >= 0)
        addRod(pivot, toVec(sceneBodies_[static_cast<std::size_t>(j.other)]->getCenterOfMassPosition()), s);
    }
    for (const auto& shard : system_->shards()) {
      const bf::bullet::ShardSurface& surf = shard->surface();
      Mat3 rot;
      Vec3 pos;
      placeFrom(shard->body()->getWorldTransform(), rot, pos);
      render::SurfaceMesh m;
      for (const btVector3& v : surf.vertices) m.positions.push_back(rot * toVec(v) + pos);
      for (std::size_t t = 0; 3 * t + 2 < surf.indices.size(); ++t)
        m.triangles.push_back({surf.indices[3 * t], surf.indices[3 * t + 1], surf.indices[3 * t + 2]});
      m.crack = surf.crack;
      s.meshes.push_back(std::move(m));
    }
  }

  const World& fem() const { return system_->femWorld(); }
  const bf::bullet::FractureSystem& system() const { return *system_; }
  const std::vector<btRigidBody*>& sceneBodies() const { return sceneBodies_; }

  // One frame: Bullet's fixed substeps of bullet.substep, as many as the frame holds (the
  // limit only guards against Bullet dropping time; it never binds).
  void step(double frameDt) {
    const double h = scene_.bulletSubstep;
    const int maxSubsteps = static_cast<int>(std::ceil(frameDt / h)) + 2;
    substeps_ += world_.stepSimulation(btScalar(frameDt), maxSubsteps, btScalar(h));
  }
  double time() const { return static_cast<double>(substeps_) * scene_.bulletSubstep; }

  // Every rigid body of the world: the scene's, the ground, and the shards.
  template <class F>
  void forEachRigid(F f) const {
    const btCollisionObjectArray& objects = world_.getCollisionObjectArray();
    for (int i = 0; i < objects.size(); ++i)
      if (const btRigidBody* b = btRigidBody::upcast(objects[i])) f(*b);
  }
  bool finite() const {
    bool ok = true;
    forEachRigid([&ok](const btRigidBody& b) {
      const btVector3 p = b.getCenterOfMassPosition(), v = b.getLinearVelocity(),
                      w = b.getAngularVelocity();
      for (int a = 0; a < 3; ++a)
        ok = ok && std::isfinite(double(p[a])) && std::isfinite(double(v[a])) &&
             std::isfinite(double(w[a]));
    });
    return ok;
  }
  Vec3 rigidMomentum() const {
    Vec3 p = Vec3::Zero();
    forEachRigid([&p](const btRigidBody& b) {
      if (b.getInvMass() > 0) p += toVec(b.getLinearVelocity()) / double(b.getInvMass());
    });
    return p;
  }
  // The FEM hash, then every rigid body's transform and velocities in world order.
  std::uint64_t hash() const {
    std::uint64_t h = stateHash(fem());
    forEachRigid([&h](const btRigidBody& b) {
      const btTransform& t = b.getWorldTransform();
      btScalar values[18];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) values[3 * r + c] = t.getBasis()[r][c];
      for (int a = 0; a < 3; ++a) {
        values[9 + a] = t.getOrigin()[a];
        values[12 + a] = b.getLinearVelocity()[a];
        values[15 + a] = b.getAngularVelocity()[a];
      }
      h = fnv1a(values, sizeof values, h);
    });
    return h;
  }

 private:
  std::unique_ptr<btCollisionShape> makeShape(const RigidShapeDef& s) {
    using K = RigidShapeDef::Kind;
    switch (s.kind) {
      case K::Sphere:
        return std::make_unique<btSphereShape>(btScalar(s.radius));
      case K::Box:
        return std::make_unique<btBoxShape>(toBt(s.halfExtents));
      case K::Capsule:
        return std::make_unique<btCapsuleShape>(btScalar(s.radius), btScalar(2.0 * s.halfHeight));
      case K::Cylinder:
        return std::make_unique<btCylinderShape>(
            btVector3(btScalar(s.radius), btScalar(s.halfHeight), btScalar(s.radius)));
      case K::ConvexHull: {
        auto hull = std::make_unique<btConvexHullShape>();
        for (const Vec3& p : s.points) hull->addPoint(toBt(p), false);
        hull->recalcLocalAabb();
        hull->optimizeConvexHull();
        return hull;
      }
      case K::Mesh: {
        const TriangleSoup soup = readObjTriangles(s.path);
        auto mesh = std::make_unique<btTriangleMesh>(/*32-bit indices*/ true, false);
        for (const auto& t : soup.triangles)
          mesh->addTriangle(toBt(soup.vertices[static_cast<std::size_t>(t[0])]),
                            toBt(soup.vertices[static_cast<std::size_t>(t[1])]),
                            toBt(soup.vertices[static_cast<std::size_t>(t[2])]));
        auto shape = std::make_unique<btBvhTriangleMeshShape>(mesh.get(), true);
        meshes_.push_back(std::move(mesh));
        return shape;
      }
    }
    throw Error("scene: unknown rigid shape kind");
  }

  // A joint's Bullet constraint: the pivot and axis in each body's own frame (from their
  // world values at the start); the two joined bodies do not collide with each other.
  void addJoint(const JointDef& j) {
    btRigidBody& a = *sceneBodies_[static_cast<std::size_t>(j.body)];
    btRigidBody* b = j.other >= 0 ? sceneBodies_[static_cast<std::size_t>(j.other)] : nullptr;
    const btTransform ta = a.getCenterOfMassTransform().inverse();
    const btVector3 pivot = toBt(j.pivot), axis = toBt(j.axis);
    std::unique_ptr<btTypedConstraint> c;
    if (j.type == JointDef::Type::Point) {
      if (b != nullptr)
        c = std::make_unique<btPoint2PointConstraint>(a, *b, ta * pivot,
                                                      b->getCenterOfMassTransform().inverse() * pivot);
      else
        c = std::make_unique<btPoint2PointConstraint>(a, ta * pivot);
    } else {
      const btVector3 axisA = ta.getBasis() * axis;
      if (b != nullptr) {
        const btTransform tb = b->getCenterOfMassTransform().inverse();
        c = std::make_unique<btHingeConstraint>(a, *b, ta * pivot, tb * pivot, axisA, tb.getBasis() * axis);
      } else {
        c = std::make_unique<btHingeConstraint>(a, ta * pivot, axisA);
      }
    }
    world_.addConstraint(c.get(), /*disableCollisionsBetweenLinkedBodies=*/true);
    joints_.push_back(std::move(c));
    jointDraws_.push_back({j.body, j.other, ta * pivot});
  }

  static void addRod(const Vec3& from, const Vec3& to, render::Snapshot& s) {
    const Vec3 d = to - from;
    const double len = d.norm();
    if (!(len > 0.0)) return;
    render::RigidShape rod;
    rod.kind = render::RigidShape::Kind::Cylinder;
    rod.halfHeight = 0.5 * len;
    rod.radius = std::clamp(0.01 * len, 0.002, 0.02);
    rod.position = 0.5 * (from + to);
    rod.rotation = Eigen::Quaterniond::FromTwoVectors(Vec3::UnitY(), d).toRotationMatrix();
    rod.framed = false;
    s.rigidBodies.push_back(std::move(rod));
  }

  btRigidBody* add(std::unique_ptr<btCollisionShape> shape, double mass, const btTransform& t,
                   double friction, double restitution) {
    btVector3 inertia(0, 0, 0);
    if (mass > 0.0) shape->calculateLocalInertia(btScalar(mass), inertia);
    states_.push_back(std::make_unique<btDefaultMotionState>(t));
    btRigidBody::btRigidBodyConstructionInfo info(btScalar(mass), states_.back().get(),
                                                  shape.get(), inertia);
    info.m_friction = btScalar(friction);
    info.m_restitution = btScalar(restitution);
    bodies_.push_back(std::make_unique<btRigidBody>(info));
    shapes_.push_back(std::move(shape));
    btRigidBody* b = bodies_.back().get();
    world_.addRigidBody(b);
    return b;
  }

  const SceneDef& scene_;
  btDefaultCollisionConfiguration config_;
  btCollisionDispatcher dispatcher_{&config_};
  btDbvtBroadphase broadphase_;
  btSequentialImpulseConstraintSolver solver_;
  btDiscreteDynamicsWorld world_{&dispatcher_, &broadphase_, &solver_, &config_};
  std::vector<std::unique_ptr<btTriangleMesh>> meshes_;
  std::vector<std::unique_ptr<btCollisionShape>> shapes_;
  std::vector<std::unique_ptr<btDefaultMotionState>> states_;
  std::vector<std::unique_ptr<btRigidBody>> bodies_;
  std::vector<std::unique_ptr<btTypedConstraint>> joints_;
  struct JointDraw {
    int body, other;
    btVector3 pivotInA;  // the pivot in the first body's centre-of-mass frame
  };
  std::vector<JointDraw> jointDraws_;
  btRigidBody* ground_ = nullptr;
  std::vector<btRigidBody*> sceneBodies_;
  std::unique_ptr<bf::bullet::FractureSystem> system_;
  std::int64_t substeps_ = 0;
};

Vec3 femMomentum(const World& w) {
  Vec3 p = Vec3::Zero();
  for (const auto& b : w.bodies()) p += b->linearMomentum();
  return p;
}

}  // namespace

json summaryToJson(const RunSummary& s) {
  json bodies = json::array();
  for (const BodySummary& b : s.bodies)
    bodies.push_back({{"name", b.name},
                      {"nodes", b.nodes},
                      {"tets", b.tets},
                      {"mass", number(b.mass)},
                      {"centroid_final", vec(b.centroid)},
                      {"velocity_final", vec(b.velocity)},
                      {"min_quality_final", number(b.minQuality)},
                      {"inverted_tets_final", count(b.inverted)},
                      {"pieces", b.pieces},
                      {"fracture_events", b.fractureEvents},
                      {"elements_split", b.elementsSplit},
                      {"fracture_passes", b.fracturePasses},
                      {"fracture_rejected", b.fractureRejected},
                      {"fracture_candidates", b.fractureCandidates},
                      {"plastic", b.plastic},
                      {"plastic_strain_max", number(b.plasticStrainMax)},
                      {"plastic_flows", b.plasticFlows}});
  json pieces = json::array();
  for (const PieceSummary& p : s.pieces)
    pieces.push_back({{"body", p.body},
                      {"tets", p.tets},
                      {"mass", number(p.mass)},
                      {"centroid", vec(p.centroid)},
                      {"velocity", vec(p.velocity)},
                      {"rest_centroid", vec(p.restCentroid)}});
  json shards = json::array();
  for (const ShardSummary& p : s.shards)
    shards.push_back({{"body", p.body},
                      {"mass", number(p.mass)},
                      {"centroid", vec(p.centroid)},
                      {"velocity", vec(p.velocity)},
                      {"rest_centroid", vec(p.restCentroid)}});
  json rigid = json::array();
  for (const RigidSummary& r : s.rigidBodies)
    rigid.push_back({{"name", r.name}, {"position", vec(r.position)}, {"velocity", vec(r.velocity)}});
  char hash[32];
  std::snprintf(hash, sizeof hash, "%016llx", static_cast<unsigned long long>(s.stateHash));
  return json{{"nodes_initial", s.nodesInitial},
              {"tets_initial", s.tetsInitial},
              {"nodes_final", s.nodesFinal},
              {"tets_final", s.tetsFinal},
              {"mass_initial", number(s.massInitial)},
              {"mass_final", number(s.massFinal)},
              {"linear_momentum_final", vec(s.linearMomentumFinal)},
              {"kinetic_energy_final", number(s.kineticEnergyFinal)},
              {"elastic_energy_final", number(s.elasticEnergyFinal)},
              {"steps", s.steps},
              {"substep_s", number(s.substep)},
              {"frames", s.frames},
              {"frames_done", s.framesDone},
              {"frames_written", s.framesWritten},
              {"sim_time_s", number(s.simTime)},
              {"wall_time_s", number(s.wallTime)},
              {"nan_detected", s.nanDetected},
              {"nan_frame", s.nanFrame >= 0 ? json(s.nanFrame) : json(nullptr)},
              {"min_quality_final", number(s.minQualityFinal)},
              {"inverted_tets_final", count(s.invertedTetsFinal)},
              {"lowest_point_final", number(s.lowestPointFinal)},
              {"state_hash", hash},
              {"pieces_final", s.piecesFinal},
              {"fracture_events", s.fractureEvents},
              {"elements_split", s.elementsSplit},
              {"fracture_passes", s.fracturePasses},
              {"contact_passes", s.contactPasses},
              {"contact_pairs_tested", s.contactPairsTested},
              {"contact_pairs", s.contactPairs},
              {"bodies", bodies},
              {"pieces", pieces},
              {"rigid_shards", s.rigidShards},
              {"shards", shards},
              {"linear_momentum_total_initial", vec(s.linearMomentumTotalInitial)},
              {"linear_momentum_total_final", vec(s.linearMomentumTotalFinal)},
              {"rigid_bodies", rigid}};
}

std::uint64_t stateHash(const World& world) {
  std::uint64_t h = kFnv1aBasis;
  auto mix = [&h](const Points& p) { h = fnv1a(p.data(), static_cast<std::size_t>(p.size()) * sizeof(double), h); };
  for (const auto& b : world.bodies()) {
    mix(b->nodes().positions);
    mix(b->nodes().velocities);
  }
  return h;
}

TetMesh loadMesh(const MeshSource& source, const std::string& meshCache) {
  switch (source.kind) {
    case MeshSource::Kind::Box:
      return makeBoxMesh(source.boxSize, source.boxCells);
    case MeshSource::Kind::File:
      return io::readMeshFile(source.path);
    case MeshSource::Kind::Geo:
      return cachedGeoMesh(source.path, source.geoSize, meshCache);
    case MeshSource::Kind::Surface:
      return cachedSurfaceMesh(source.path, source.geoSize, source.hollow, source.surfaceScale,
                               meshCache);
  }
  throw Error("scene: unknown mesh kind");
}

std::unique_ptr<World> buildWorld(const SceneDef& scene, const std::string& meshCache) {
  auto world = std::make_unique<World>(scene.world);
  for (std::size_t i = 0; i < scene.bodies.size(); ++i) {
    const SceneBody& b = scene.bodies[i];
    // Mesh errors name the file, or the scene key for a generated box.
    const std::string source = b.mesh.kind == MeshSource::Kind::Box
                                   ? "bodies[" + std::to_string(i) + "].mesh.box"
                                   : b.mesh.path;
    world->addBody(loadMesh(b.mesh, meshCache), b.def, source);
  }
  return world;
}

RunSummary runScene(const SceneDef& scene, const std::string& outDir, const RunOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [&t0] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  if (options.writeFiles) {
    makeDirectory(outDir);
    if (scene.output.obj) io::writeCrackMtl((fs::path(outDir) / kMtlFile).string());
  }
  // FEM-only scenes step a bf::World exactly as before rigid bodies existed; scenes with rigid
  // bodies step Bullet, with the FEM bodies in a FractureSystem.
  std::unique_ptr<World> world;
  std::unique_ptr<BulletScene> bullet;
  if (scene.rigidBodies.empty())
    world = buildWorld(scene, options.meshCache);
  else
    bullet = std::make_unique<BulletScene>(scene, options.meshCache);
  const World& fem = bullet ? bullet->fem() : *world;
  auto healthy = [&] { return worldFinite(fem) && (!bullet || bullet->finite()); };

  RunSummary s;
  s.frames = scene.frameCount();
  s.substep = bullet ? scene.bulletSubstep : world->substep();
  for (const auto& b : fem.bodies()) {
    s.nodesInitial += b->nodeCount();
    s.tetsInitial += b->elementCount();
    s.massInitial += b->totalMass();
  }
  s.linearMomentumTotalInitial = femMomentum(fem) + (bullet ? bullet->rigidMomentum() : Vec3::Zero());

  std::vector<io::PvdSeries> series;
  if (options.writeFiles && scene.output.vtu)
    for (const auto& b : fem.bodies())
      series.emplace_back((fs::path(outDir) / (b->name() + ".pvd")).string());
  const double frameDt = 1.0 / scene.fps;
  // Pictures: the rigid shapes' local geometry once, then a snapshot per rendered frame.
  std::unique_ptr<Pictures> pictures;
  std::vector<render::RigidShape> rigidShapes;
  if (options.writeFiles && options.images && scene.output.images) {
    pictures = std::make_unique<Pictures>(scene.output, outDir, s.frames);
    for (const RigidBodyDef& r : scene.rigidBodies)
      rigidShapes.push_back(rigidShapeSnapshot(r.shape, r.mass == 0.0));
  }
  auto picture = [&](int frame, bool written) {
    if (!pictures || !pictures->needs(frame, written)) return;
    render::Snapshot snap;
    for (const auto& b : fem.bodies()) snap.meshes.push_back(surfaceSnapshot(*b));
    if (bullet) bullet->addToSnapshot(rigidShapes, snap);
    snap.ground = groundSnapshot(scene.world.ground);
    snap.time = bullet ? bullet->time() : world->time();
    pictures->add(frame, snap, written);
  };
  auto output = [&](int frame) {
    if (!options.writeFiles) return;
    const auto& bodies = fem.bodies();
    for (std::size_t i = 0; i < bodies.size(); ++i) {
      const std::string vtu = writeFrame(*bodies[i], scene.output, outDir, frame);
      if (!vtu.empty()) {
        series[i].add(frame * frameDt, vtu);
        series[i].write();  // rewritten each time so an interrupted run still has an index
      }
    }
    ++s.framesWritten;
  };

  const Progress progress(options.progress);
  std::optional<Error> failure;
  try {
    output(0);
    picture(0, true);
    for (int f = 1; f <= s.frames; ++f) {
      if (bullet)
        bullet->step(frameDt);
      else
        world->step(frameDt);
      s.framesDone = f;
      if (!healthy()) {
        s.nanDetected = true;
        s.nanFrame = f;
        break;
      }
      const bool written = f % scene.output.everyFrames == 0 || f == s.frames;
      if (written) output(f);
      picture(f, written);
      progress.update(f, s.frames, bullet ? bullet->time() : world->time(), elapsed());
    }
  } catch (const Error& e) {
    failure = e;  // summarise what was reached, then report
  }
  progress.finish();
  if (pictures) {
    try {
      pictures->finish();  // the sheet of what was reached, also after a NaN stop or an error
    } catch (const Error& e) {
      if (!failure) failure = e;
    }
  }

  const bool ok = !s.nanDetected && healthy();
  finalState(fem, ok, s);
  s.linearMomentumTotalFinal = s.linearMomentumFinal;
  if (bullet) {
    s.simTime = bullet->time();
    s.stateHash = bullet->hash();
    s.rigidShards = bullet->system().rigidShardCount();
    for (const auto& shard : bullet->system().shards()) {
      const btRigidBody& b = *shard->body();
      const double m = b.getInvMass() > 0 ? 1.0 / double(b.getInvMass()) : 0.0;
      s.shards.push_back({shard->sourceName(), m, toVec(b.getCenterOfMassPosition()),
                          toVec(b.getLinearVelocity()), shard->restCentroid()});
    }
    s.linearMomentumTotalFinal += ok ? bullet->rigidMomentum() : Vec3::Constant(kNaN);
    for (std::size_t i = 0; i < scene.rigidBodies.size(); ++i) {
      const btRigidBody& b = *bullet->sceneBodies()[i];
      s.rigidBodies.push_back({scene.rigidBodies[i].name, toVec(b.getCenterOfMassPosition()),
                               toVec(b.getLinearVelocity())});
    }
  }
  s.wallTime = elapsed();
  if (options.writeFiles) {
    json j = summaryToJson(s);
    if (failure) j["error"] = failure->what();
    writeSummary((fs::path(outDir) / "summary.json").string(), j);
  }
  if (failure) throw *failure;
  return s;
}

}  // namespace bf::scene
