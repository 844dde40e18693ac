#pragma once
// A sleeping fracture body as a static body in Bullet's own solver (FractureSystemDef::resting,
// RestingDef says what and why). Every tick, after the FEM step, this class makes Bullet
// contact manifolds between each held body and the rigid bodies near it, from the coupling's
// exact geometry; Bullet's solver takes them with its own, and they are released after it
// (the tick hook's action), so no manifold of ours outlives a tick. The points found for a
// rigid body are kept while it moves less than half the contact margin (as Bullet's persistent
// manifolds), with their impulses for warm starts.

#include <cstdint>
#include <map>
#include <memory>
#include <utility>
#include <vector>

#include "bullet_fracture/bullet/fracture_body.h"
#include "bullet_fracture/bullet/fracture_system.h"
#include "bullet_fracture/bullet/precision.h"
#include "bullet_math.h"
#include "shape_geometry.h"
#include "tet_broadphase.h"

class btCollisionObject;
class btCollisionShape;
class btDiscreteDynamicsWorld;
class btPersistentManifold;

BF_BULLET_BEGIN

class RestingContact {
 public:
  RestingContact(btDiscreteDynamicsWorld& world, const FractureSystemDef& def);
  // Releases the manifolds still held (none between ticks).
  ~RestingContact();
  RestingContact(const RestingContact&) = delete;
  RestingContact& operator=(const RestingContact&) = delete;

  // Before the coupling gathers, in a tick of dt seconds: a held body whose FEM woke (from
  // outside: its own constraints, a force, another fracture body) or that a rigid body wakes by
  // RestingDef's rules is let go, and its FEM woken. The last tick's manifolds go first.
  void beforeStep(double dt);
  // After the FEM advanced: every body asleep is held (unless a body it fell asleep under
  // already moves enough to wake it: then it is woken), and the manifolds of this tick are
  // made (Bullet's solver, which runs next, takes them with its own).
  void afterStep(const std::vector<std::unique_ptr<FractureBody>>& bodies);
  // After Bullet's solver: the manifolds are released (their impulses kept for warm starts).
  void endTick();
  // A body is going away (its manifolds and its hold are dropped, its object left as found).
  void forget(const FractureBody* body);

  // Bodies held, manifolds made this tick, and their contact points.
  int heldCount() const { return static_cast<int>(held_.size()); }
  int manifoldCount() const { return static_cast<int>(manifolds_.size()); }
  int pointCount() const;

 private:
  // One contact point, in the terms of Bullet's btManifoldPoint: A the rigid body, B the
  // fracture body (whose collision object is at the identity).
  struct Point {
    bf::Vec3 localA{0, 0, 0};   // on the rigid body, its frame, m
    bf::Vec3 worldB{0, 0, 0};   // on the fracture body, world, m
    bf::Vec3 normalB{0, 0, 0};  // from the fracture body towards the rigid body, world
    double distance = 0.0;      // m, negative when overlapping
    std::int64_t feature = 0;   // node (>= 0) or corner probe (< 0): warm starts follow it
    double impulse = 0.0, lateral1 = 0.0, lateral2 = 0.0;  // last tick's, N s
    // The depth Bullet's solver is not shown, m (>= 0): an overlap the point already had when it
    // was first seen, which only shrinks (see RestingContact::allow).
    double allowance = 0.0;
  };
  // The points of one rigid body against one held body, at the rigid body's transform then.
  struct Pair {
    std::vector<Point> points;
    const btCollisionShape* shape = nullptr;  // the shape prims was flattened from
    std::vector<Primitive> prims;
    bf::Vec3 origin{0, 0, 0};
    bf::Mat3 basis = bf::Mat3::Identity();
    bool used = false;
    bool computed = false;
  };
  // A surface face of a held body (which does not move): its plane, and the inverse of its
  // owning tet's edge matrix (barycentric coordinates of a point inside it). Made at first use.
  struct Face {
    bf::Vec3 a{0, 0, 0}, n{0, 0, 0};  // first corner, outward unit normal
    bf::Vec3 ab{0, 0, 0}, ac{0, 0, 0};
    double area2 = 0.0;               // |ab x ac|, m^2 (0: degenerate, never a contact)
    double depth = 0.0;               // the owning tet's smallest altitude, m
    bf::Vec3 t0{0, 0, 0};             // the owning tet's first corner
    bf::Mat3 inverse = bf::Mat3::Zero();
    bool ready = false;
  };
  struct Held {
    FractureBody* body = nullptr;
    std::unique_ptr<TetBroadphase> tree;
    std::vector<Face> faces;  // per surface face
    std::vector<ObjectKey> onset;  // the rigid bodies touching it when it fell asleep (sorted)
    double wakeEnergy = 0.0;       // J
    bool fresh = false;            // held in this tick's afterStep
    // The body as one rigid body (at its hold): for the energy a change of its load gives it.
    double mass = 0.0;                          // kg
    bf::Vec3 centre{0, 0, 0};                   // centre of mass, m
    bf::Mat3 invInertia = bf::Mat3::Zero();     // about the centre, world, 1/(kg m^2)
    // What Bullet's solver put on it in the last tick (linear, N s; angular about the centre,
    // N m s), and in the first tick Bullet alone carried what rests on it (RestingContact::load).
    bf::Vec3 impulse{0, 0, 0}, angular{0, 0, 0};
    bf::Vec3 baseImpulse{0, 0, 0}, baseAngular{0, 0, 0};
    int solvedTicks = 0;  // Bullet solves since the hold
    bool loaded = false;  // the load changed enough to wake it (beforeStep lets it go)
    std::map<ObjectKey, Pair> pairs;  // lookup only; iterated only to drop unused entries
  };

  void hold(FractureBody& body);
  // After Bullet's solver: the impulses it gave each held body, and whether they changed
  // enough since the body was held to wake it.
  void load();
  void release(Held& h, bool wakeFem);
  // The dynamic and kinematic rigid bodies whose bounds meet h's body's bounds (grown by the
  // margin), passing the collision filters, in the world's object order.
  void near(const Held& h, std::vector<const btCollisionObject*>& out);
  // Whether `object`'s bounds, grown by the margin and `reach` (m), meet a boundary tet of h's
  // body (faces_ and nodes_ get what they meet).
  bool touches(Held& h, const btCollisionObject& object, double reach);
  // Whether `object` wakes h's body in a tick of dt seconds (the rules in the file comment).
  bool wakes(Held& h, const btCollisionObject& object, double dt);
  const Face& face(Held& h, std::int32_t f) const;
  // The largest kinetic energy of `object`'s motion at pair's contact points (RestingContact
  // wakes), J; with `forces`, of its velocities after this tick's forces act on them.
  double contactEnergy(const btCollisionObject& object, const Pair& pair, bool forces) const;
  // Point p's allowance after its distance changed (seen: it had one before; fresh: its body
  // was held in this tick).
  static void allow(Point& p, bool seen, bool fresh);
  // Brings pair `pair` of h's body against `object` up to date with its transform now.
  void update(Held& h, const btCollisionObject& object, Pair& pair);
  // Recomputes pair `pair` of h's body against `object` at its transform now.
  void computePoints(Held& h, const btCollisionObject& object, Pair& pair);
  void makeManifolds(const Held& h, const btCollisionObject& object, Pair& pair);

  btDiscreteDynamicsWorld& world_;
  FractureSystemDef def_;
  double tick_ = 0.0;  // this tick, s
  std::vector<Held> held_;  // in the order the bodies fell asleep
  struct Made {
    btPersistentManifold* manifold;
    Pair* pair;                // whose points' impulses it reports back
    const FractureBody* body;  // the held body it touches
  };
  std::vector<Made> manifolds_;
  bool solving_ = false;  // afterStep made this tick's manifolds (or none): Bullet's solver is next
  HullCache hulls_;
  std::vector<const btCollisionObject*> objects_, found_;
  std::vector<std::pair<const btCollisionObject*, Pair*>> touched_;  // afterStep: this tick's pairs of a body
  std::vector<std::int32_t> faces_, nodes_;
  struct Probe {
    bf::Vec3 local, world;  // a corner of the rigid shape: its frame, the world (m)
    std::int64_t id;
  };
  std::vector<Probe> probes_;
  struct Best {  // computePoints: the face chosen for a corner so far
    std::int32_t face = -1;
    double s = 0.0;  // signed distance above it, m
    bool inside = false;
    bf::Vec3 q{0, 0, 0}, n{0, 0, 0};
  };
  std::vector<Best> best_;
};

BF_BULLET_END
