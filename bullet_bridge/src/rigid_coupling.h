#pragma once
// Penalty contact between FEM nodes and Bullet rigid bodies, with the touching rigid bodies
// sub-cycled through the FEM's substeps (fracture_system.h describes the step).

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <tuple>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <Eigen/LU>

#include "bullet_fracture/bullet/fracture_body.h"
#include "bullet_fracture/bullet/fracture_system.h"
#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/page_populate.h"
#include "bullet_fracture/world.h"
#include "bullet_math.h"
#include "shape_geometry.h"
#include "tet_broadphase.h"

class btCollisionObject;
class btCollisionShape;
class btDiscreteDynamicsWorld;
class btPersistentManifold;
class btRigidBody;

BF_BULLET_BEGIN

// Groups n items by key(i) in [0, groups), a stable counting sort: begin (groups + 1 entries)
// gets each group's start in order, order the items' indices group by group, each group in item
// order. next is scratch. The buffers keep their capacity from call to call.
template <class Key>
void groupByKey(std::size_t n, std::size_t groups, Key key, std::vector<int>& begin, std::vector<int>& order,
                std::vector<int>& next) {
  begin.assign(groups + 1, 0);
  for (std::size_t i = 0; i < n; ++i) ++begin[static_cast<std::size_t>(key(i)) + 1];
  for (std::size_t g = 0; g < groups; ++g) begin[g + 1] += begin[g];
  order.resize(n);
  next.assign(begin.begin(), begin.end() - 1);
  for (std::size_t i = 0; i < n; ++i) order[static_cast<std::size_t>(next[static_cast<std::size_t>(key(i))]++)] = static_cast<int>(i);
}

class RigidCoupling : public bf::SubstepListener, public bf::ExternalEndCheck {
 public:
  RigidCoupling(btDiscreteDynamicsWorld& world, const FractureSystemDef& def);
  ~RigidCoupling() override;

  // Before the FEM advances by `dt`: the rigid bodies near each body and the candidate nodes.
  // singleSubstep: the FEM takes this Bullet substep in one implicit substep, so the face
  // contacts are tested at the state gathered here and nothing moves before that.
  void gather(const std::vector<std::unique_ptr<FractureBody>>& bodies, double dt,
              const bf::Vec3& gravity, bool singleSubstep = false);
  void beforeSubstep(bf::World& world, double t, double h) override;
  void afterSubstep(bf::World& world, double t, double h) override;
  // Implicit: after a solve of `body`'s substep, the look-ahead contacts that would pull at its
  // end state, or end it apart, leave the system and those that would push join it again;
  // true if the set changed (the substep is solved again).
  bool rewriteAfterSolve(bf::FemBody& body, int round) override;
  // After the FEM advanced: each dynamic rigid body gets its net contact impulse.
  void finish(double dt);
  // After Bullet's solver (the tick hook's action): what the stacked bodies' supports took is
  // kept as their next tick's load, and the supports' manifolds are released.
  void endTick();
  // A body is going away, or its nodes were renumbered (old -> new, -1 gone).
  void forget(const FractureBody* body);
  void remapNodes(const FractureBody* body, const std::vector<std::int32_t>& nodeMap);
  // Pieces are about to leave `body` (leavingPiece[piece] != 0, by its pieceOf() labels): the
  // loads the stand-ins left for this tick on their nodes become those nodes' velocity change
  // now, so the shards take that momentum with them instead of it being lost.
  void handOverLoads(FractureBody* body, const std::vector<std::uint8_t>& leavingPiece);

  int proxyCount() const { return static_cast<int>(proxies_.size()); }
  int candidateCount() const { return static_cast<int>(candidates_.size()); }
  int activeCount() const { return active_; }
  int faceCandidateCount() const { return static_cast<int>(faces_.size()); }

 private:
  struct Proxy {
    const btCollisionObject* object = nullptr;
    btRigidBody* body = nullptr;  // null for a static collision object
    bool dynamic = false;         // sub-cycled under the contact forces
    // A dynamic rigid body, awake or asleep: its springs are sized by its mass and see its
    // capped depth either way, so one falling asleep on a fracture body keeps its load (taken
    // as static, a 4.1 kg ball asleep in the shatter benchmark's crater pushed its whole depth
    // out of the slab in one tick and broke it again).
    bool movable = false;
    bool moves = false;           // canMove(): can push a sleeping fracture body
    double invMass = 0.0;
    bf::Vec3 invInertiaLocal{0, 0, 0};
    bf::Vec3 linearFactor{1, 1, 1}, angularFactor{1, 1, 1};
    bf::Vec3 gravity{0, 0, 0};
    // Stacked: Bullet has a contact manifold between it and a dynamic body the coupling does
    // not move (a box on this box). Its contacts with the fracture bodies are then also
    // supports in Bullet's solver (RigidCoupling::supportStacked): what those supports take
    // the fracture bodies carry in the next tick, at the contacts' nodes.
    bool stacked = false;
    // What rests on it (RigidCoupling::gatherPassengers) is moved with it along `up` in the
    // coupling: its linear inverse mass is invMass (1 - carriedShare up up^T), carriedShare their
    // mass over its own and theirs (0: nothing); it leaves the coupling at their common velocity.
    double carriedShare = 0.0;
    bf::Vec3 up{0, 0, 0};
    bf::Vec3 x{0, 0, 0};                   // centre of mass (the collision object's origin)
    Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
    bf::Mat3 r = bf::Mat3::Identity();
    bf::Vec3 v{0, 0, 0}, w{0, 0, 0};
    bf::Vec3 force{0, 0, 0}, torque{0, 0, 0};      // this FEM substep
    bf::Vec3 impulse{0, 0, 0}, angular{0, 0, 0};   // this Bullet substep
    double friction = 0.0, restitution = 0.0;
    std::vector<Primitive> prims;
    // Contacts sharing this body's mass: each node spring sees 1/share of it, so together
    // they stay within its stability bound (a small shard touched by many FEM nodes would be
    // overloaded). The candidate count of this Bullet substep: an upper bound on the contacts,
    // and fixed while the FEM substeps run (a spring stiffening under an existing depth would
    // make energy).
    int share = 0;
    int touching = 0;  // contacts so far in this substep
  };
  struct Tri {
    int prim;
    std::array<bf::Vec3, 3> p;  // in the primitive's frame
  };
  struct Candidate {
    int body;         // index into bodies_
    std::int32_t node;
    int proxy;
    int triBegin = 0, triEnd = 0;  // triangles gathered for mesh primitives
    double mu = 0.0, zeta = 1.0;
    bool anchored = false;
    bf::Vec3 anchor{0, 0, 0};  // friction anchor in the rigid body's frame
    double allowance = -1.0;   // explicit: depth the spring leaves out, m (< 0: not yet seen)
    // The exact distance (m) and normal gather found: the first substep's own while it starts
    // from the gathered state (gatheredState_), so beforeSubstep takes them then.
    double distance = 0.0;
    bf::Vec3 normal{0, 0, 0};
  };
  // A surface triangle against one convex primitive: the primitive's deepest point below the
  // face (its support point along the inward normal) is what a node-only test would miss.
  struct FaceCandidate {
    int body;
    std::array<std::int32_t, 3> nodes;
    std::int32_t element;  // owning tet (its smallest altitude bounds a believable depth)
    int proxy;
    int prim;
    double mu = 0.0, zeta = 1.0;
    // The primitive's corner probes that can reach the face within this Bullet substep:
    // faceProbes_[probeBegin, probeEnd) (unused for primitives without probes).
    int probeBegin = 0, probeEnd = 0;
    double allowance = -1.0;  // explicit, primitives without probes: as Candidate::allowance
  };
  struct FaceHit {
    double depth;        // metres, > 0 when the support point is below the face
    bf::Vec3 normal;    // outward face normal
    bf::Vec3 point;     // support point, world
    bf::Vec3 weights;   // barycentric weights of its projection on the face
    double fade;        // 1 inside the face, falling to 0 at its corners
  };
  // Contact of `point` (world) with the face; false if it is not below the face's interior.
  // above > 0 (metres): also a point up to that far above the face (hit.depth >= -above).
  bool faceHit(const FaceCandidate& c, const bf::Vec3& point, FaceHit& hit, double above = 0.0) const;
  // Explicit integrator: the face contact's force over substep h (seconds); `allowance` is the
  // contact's (Candidate::allowance).
  void faceForce(const FaceCandidate& c, Proxy& p, const FaceHit& hit, double kappa, double kinetic,
                 double h, double& allowance);
  // Explicit integrator: the depth (m, >= 0) a contact's spring sees at penetration `depth`
  // (m) and normal relative velocity vn (m/s, < 0 approaching) over substep h (s), given its
  // allowance (m, updated). A contact first seen already deeper than its approach explains (a
  // shard born inside the crater it came from, a body placed inside) gets that excess as its
  // allowance, which shrinks by contact.maxPushVelocity h per substep: the spring leaves it
  // out, so the overlap is pushed out at that speed at most, as the implicit coupling does,
  // instead of flinging the body out with the energy of a spring compressed from nothing. The
  // approach is stopped in full, and a load carried in full. Static and kinematic bodies get
  // no allowance.
  double springDepth(const Proxy& p, double depth, double vn, double h, double& allowance) const;

  // Implicit integrator: a contact whose spring the FEM's backward-Euler substep takes
  // implicitly (FemBody::externalJacobian). The force on the contact's nodes (total, shared
  // out by `weights`) at the end of the substep is
  //   g - k h vbar1 - c (vbar1 - vbar0),  g = f0 + k h vr1 + c (vr1 - vr0),
  // vbar the weighted node velocity, vr the rigid body's velocity at the contact point: f0 at
  // the start state, vr1 the rigid body's predicted (backward-Euler) end velocity there.
  struct ImplicitContact {
    int body = 0;
    int proxy = 0;
    int count = 1;                             // 1: a node, 3: a face
    std::array<std::int32_t, 3> nodes{0, 0, 0};
    bf::Vec3 weights{1, 0, 0};
    bf::Vec3 arm{0, 0, 0};                     // contact point - rigid centre of mass, world, m
    bf::Mat3 k = bf::Mat3::Zero();             // N/m
    bf::Mat3 c = bf::Mat3::Zero();             // N s/m
    bf::Vec3 f0{0, 0, 0}, g{0, 0, 0};          // N, on the nodes
    bf::Vec3 vr0{0, 0, 0}, vbar0{0, 0, 0};     // m/s
    // Look-ahead: a node farther than the margin from the rigid body at the start, which its
    // start velocities would carry in. Its spring may only push: it is in the system only
    // while its end force along `normal` pushes.
    bool lookAhead = false;
    // Speculative: a node or face within the margin that the start velocities do not carry
    // in (a body at rest on another that gravity or a third body presses onto it within the
    // substep). One-sided like a look-ahead spring, but out of the system until an end state
    // would go in.
    bool speculative = false;
    double gap0 = 0.0;  // speculative: the start gap along `normal`, m (>= 0)
    bool active = true;     // in the FEM's system (always, unless lookAhead or speculative)
    bool wanted = true;     // rewriteAfterSolve's verdict at the last end state
    int candidate = -1;     // node contacts: index into candidates_
    bf::Vec3 normal{0, 0, 0};  // the direction the contact pushes the nodes, world
    // Sliding: a damper cf (N s/m) on the end tangential relative velocity, in k, c and f0
    // (setSlide). Its limit is slideMu times a normal force, its cap slideCap (N s/m); u0t is
    // the start tangential relative velocity (nodes minus rigid body), m/s. slideMu 0: none.
    double slideMu = 0.0, slideCap = 0.0, cf = 0.0;
    bf::Vec3 u0t{0, 0, 0};
    // Inside a dynamic rigid body deeper than contact.maxPushVelocity allows in one substep:
    // the spring force the cap takes away (N, along `normal`), and whether f0 has it back
    // (writeImplicitBody decides: only where the push-out would not fling the body).
    double capped = 0.0;
    bool uncapped = false;
    bool oneSided() const { return lookAhead || speculative; }
  };
  // Gives contact ic its depth beyond the cap back (true) or takes it away (false).
  static void setUncapped(ImplicitContact& ic, bool on);
  // A Bullet contact point (from the last tick's manifolds) between a dynamic rigid body the
  // FEM touches and a static or kinematic body (ContactDef::supportDamping): a damper on the
  // point's velocity relative to that body while the coupling moves the rigid body, pushing
  // only, along the surface within Coulomb's limit. No depth: Bullet's solver removes that.
  struct Support {
    bf::Vec3 local{0, 0, 0};   // contact point from the centre of mass, rigid body frame, m
    bf::Vec3 normal{0, 0, 0};  // pushes the rigid body, world
    bf::Vec3 vOther{0, 0, 0};  // the supporting body's velocity at the point, m/s
    double mu = 0.0;           // Bullet's combined friction
    double tangent = 1.0;      // tangential damper over the normal one (Coulomb's limit)
    bool active = true;
  };
  using Vec6 = Eigen::Matrix<double, 6, 1>;
  using Mat36 = Eigen::Matrix<double, 3, 6>;
  using Mat66 = Eigen::Matrix<double, 6, 6>;
  // The velocity of a point at `arm` (m) from a rigid body's centre of mass: J (v, w) = v + w x arm.
  static Mat36 pointMap(const bf::Vec3& arm);
  // Proxy pi's supports: supports_[supportBegin_[pi], supportBegin_[pi + 1]).
  bool held(std::size_t pi) const { return supportBegin_[pi + 1] > supportBegin_[pi]; }
  // A rigid body's inverse mass matrix (linear, angular), world: M^-1 (6 x 6), 1/kg and 1/(kg m^2).
  static Mat66 inverseMassMatrix(const Proxy& p);
  // Gravity's change of a rigid body's (linear, angular) velocity over a substep of h: (h g, 0).
  static Vec6 gravityChange(const Proxy& p, double h);
  // Adds proxy pi's active supports over a substep of h to hs (h sum J^T D J) and r
  // (h sum J^T D (vOther - vr0)), as the rigid body's backward-Euler step takes them.
  void addSupports(std::size_t pi, double h, Mat66& hs, Vec6& r) const;
  // Support s's force on proxy p (N, world) at p's velocity change dv over a substep of h.
  bf::Vec3 supportForce(const Support& s, const Proxy& p, const Vec6& dv, double h) const;
  // The supports of the dynamic proxies, from Bullet's manifolds (their order within a proxy).
  void gatherSupports();
  // The velocity Bullet's solver leaves proxy p with after the impulse finish applies (its own
  // gravity in; carrying passengers, the coupling's velocity for both), m/s.
  static bf::Vec3 velocityAfterSolver(const Proxy& p, double dt);
  // The dynamic bodies the coupling does not move that rest on one it does (a box on a box on
  // a slab), by Bullet's manifolds of the last tick: their mass is added to the one they rest
  // on. Bullet's solver, after the coupling, would otherwise push it into the FEM under their
  // weight every tick (a 0.5 kg box under 0.3-1.5 kg sank through a 5 cm slab at 5-30 cm/s).
  void gatherPassengers();
  struct Rest {
    const btCollisionObject* upper;
    const btCollisionObject* lower;
    bool touching;  // in contact over the tick, not just within the margin
    double friction;  // the contact's combined friction (Bullet's, of its first resting point)
    bool rider = false;  // the upper body rides the lower (gatherRiders)
  };
  std::vector<Rest> rests_;
  // rests_ by body (indexRests): the bodies in some rest, sorted by address (for lookups only;
  // nothing iterates over them), and per body the number of rests it is the upper body of and
  // the rests it is the lower body of, in ascending rest order. So a stack's walk costs what it
  // visits, not the world's resting contacts at every step.
  std::vector<const btCollisionObject*> restBodies_;
  std::vector<int> restsUnder_;    // per body: rests it is the upper body of
  std::vector<int> restsOnBegin_;  // per body + 1: offsets into restsOn_ (groupByKey)
  std::vector<int> restsOn_;       // rest indices, by lower body, ascending
  void indexRests();
  // The body's place in restBodies_, -1 if it is in no rest.
  int restBodyId(const btCollisionObject* body) const;
  // f(rest index) for the rests whose lower body is `body`, in rests_ order.
  template <class F>
  void forRestIndicesOn(const btCollisionObject* body, F&& f) const {
    const int id = restBodyId(body);
    if (id < 0) return;
    for (int a = restsOnBegin_[static_cast<std::size_t>(id)]; a < restsOnBegin_[static_cast<std::size_t>(id) + 1]; ++a)
      f(static_cast<std::size_t>(restsOn_[static_cast<std::size_t>(a)]));
  }
  // f(rest) for the rests whose lower body is `body`, in rests_ order.
  template <class F>
  void forRestsOn(const btCollisionObject* body, F&& f) const {
    forRestIndicesOn(body, [&](std::size_t i) { f(rests_[i]); });
  }
  // Whether p moves `rest`'s upper body with it in the coupling (gatherPassengers): it rests on
  // p, rides no one and is no dynamic proxy itself.
  bool carries(const Proxy& p, const Rest& rest) const;
  double supportedMass(const btCollisionObject* body, int depth) const;
  // A proxy carrying passengers got the impulse `along` (N s along up) in the coupling, moving
  // them with it: their share goes to them by mass (shareCarried), so that in Bullet's solver
  // the stack already moves together along up and their contacts need not pass it on. Returns
  // what they took from it (N s, world; dt the tick, s).
  bf::Vec3 shareCarried(const Proxy& p, double along, double dt);
  struct Carried {
    double normal = 0.0;        // along up, N s (this body and those on it)
    bf::Vec3 friction{0, 0, 0};  // this body's from the one below, N s
  };
  Carried giveCarried(const Proxy& p, const Rest& rest, double belowMass, double perMass, double weight, double dt,
                      int depth);
  int supportCount(const btCollisionObject* body) const;
  // Where a contact acts on a fracture body: a node (count 1) or a face's nodes and weights.
  struct NodeSet {
    const FractureBody* body = nullptr;
    int count = 1;
    std::array<std::int32_t, 3> nodes{0, 0, 0};
    bf::Vec3 weights{1, 0, 0};
  };
  // The contacts of each stacked rigid body with the fracture bodies this substep (finish
  // makes them supports in Bullet's solver): the point from its centre, world, m, the normal
  // from the fracture body towards it, and where it acts on the fracture body.
  struct StackContact {
    int proxy;
    bf::Vec3 arm, normal;
    NodeSet at;
  };
  std::vector<StackContact> stackContacts_;
  void noteStacked(const Proxy& p, int proxy, const bf::Vec3& arm, const bf::Vec3& normal, const NodeSet& at);
  // The stand-ins' impulses of the last tick on the nodes under them (N s), carried by the FEM
  // as constant forces over this tick (addStackLoads, in each substep's external forces).
  struct NodeLoad {
    const FractureBody* body;
    std::int32_t node;
    bf::Vec3 impulse;
  };
  std::vector<NodeLoad> nodeLoads_;
  std::vector<std::uint8_t> leavingScratch_;  // handOverLoads: per node, whether it leaves
  std::vector<std::uint8_t> predictTried_;    // predictSpeculative: per contact of the proxy, whether it joined
  double tick_ = 0.0;  // this Bullet substep, s
  void addStackLoads(std::size_t bi);
  // finish: each stacked rigid body's contacts with the fracture bodies as contacts with a
  // static stand-in in Bullet's solver, which hold it where the coupling moves it (no deeper),
  // under what is stacked on it.
  void supportStacked(double dt);
  struct StandIn {
    btPersistentManifold* manifold;
    const btCollisionObject* object;
    ObjectKey key;
  };
  std::vector<StandIn> standIns_;
  std::unique_ptr<btCollisionObject> standIn_;  // static, not in the world
  std::unique_ptr<btCollisionShape> standInShape_;
  // Each stacked body's last stand-in points (its frame; world; normal), kept while it has no
  // contact with the FEM (a box pushed out of the slab is just above it for a tick).
  struct StackPoint {
    bf::Vec3 local, world, normal;
    NodeSet at;
  };
  std::map<ObjectKey, std::vector<StackPoint>> stackPoints_;
  std::vector<StackPoint> stackScratch_;
  std::vector<ObjectKey> stackUsed_;
  // Support s's damper on proxy p over a substep of h (s), N s/m, world.
  bf::Mat3 supportDamper(const Support& s, const Proxy& p, double h) const;
  // A dynamic body resting on one proxy alone that touches no fracture body (a box on a box
  // on the slab): a rider. Its contact points with the proxy are stiff dampers like the
  // supports, and its own backward-Euler step under them is eliminated into the proxy's (the
  // Schur complement), so that the coupling moves the stack with its whole inertia; the
  // rider takes its velocity change itself (finish). (Carried through Bullet's solver, a box
  // twenty times heavier than the one under it, explicit, rocked on the slab until it was
  // thrown off.)
  struct Rider {
    btRigidBody* body = nullptr;
    double invMass = 0.0;
    bf::Vec3 invInertiaLocal{0, 0, 0};
    bf::Vec3 x{0, 0, 0};  // centre of mass, m
    Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
    bf::Mat3 r = bf::Mat3::Identity();
    bf::Vec3 v{0, 0, 0}, w{0, 0, 0}, gravity{0, 0, 0};
    bf::Vec3 impulse{0, 0, 0}, angular{0, 0, 0};  // the contacts', this Bullet substep
    int contactBegin = 0, contactEnd = 0;         // into riderContacts_
    // Its step's system (riderSystem) at this state, contact set and substep; `cached` is
    // false once any of them changed. (Rebuilt and factorised on every call, it was made three
    // times a substep: adding the rider, deciding its contacts and stepping it.)
    struct System {
      // Factorised once so that its state is defined: a default LDLT leaves its info unset,
      // and copying the rider copied that (UndefinedBehaviorSanitizer: an invalid enum load).
      System() { s.compute(Mat66::Identity()); }
      Eigen::LDLT<Mat66> s;
      Mat66 c = Mat66::Zero();
      Vec6 e = Vec6::Zero();
      double h = 0.0;
      bool cached = false;
    };
    mutable System system;
  };
  struct RiderContact {
    bf::Vec3 onProxy{0, 0, 0};  // the point from the proxy's centre of mass, its frame, m
    bf::Vec3 onRider{0, 0, 0};  // from the rider's, its frame, m
    bf::Vec3 normal{0, 0, 0};   // from the proxy towards the rider, world
    double gap = 0.0;           // apart (> 0) closed over the tick; inside (< 0) opened by erp of it, m
    double mu = 0.0;            // Bullet's combined friction
    double tangent = 1.0;       // as Support::tangent
    bool active = true;
  };
  std::vector<Rider> riders_;
  std::vector<RiderContact> riderContacts_;
  std::vector<int> riderBegin_;  // per proxy pi: riders_[riderBegin_[pi], riderBegin_[pi + 1])
  std::vector<Rider> riderFound_;     // gatherRiders' scratch: in the manifolds' order,
  std::vector<int> riderFoundProxy_;  // their proxies,
  std::vector<int> riderOrder_;       // and their order by proxy
  bool carriesRiders(std::size_t pi) const {
    return pi + 1 < riderBegin_.size() && riderBegin_[pi + 1] > riderBegin_[pi];
  }
  // The riders of the proxies, from rests_ (gatherPassengers): an upper body touching only its
  // lower one, a stacked proxy, and no fracture body. Explicit integrator only (below).
  void gatherRiders();
  // Rider k's step over a substep of h with its proxy's velocity change dv: (M + h H) du =
  // e + C dv, H its active contacts' dampers, e its gravity and the dampers at the start
  // velocities; out: the factorised S = M + h H, C and e.
  const Rider::System& riderSystem(std::size_t k, double h) const;
  // Adds proxy pi's riders, eliminated, to its step's hs and r (as addSupports).
  void addRiders(std::size_t pi, double h, Mat66& hs, Vec6& r) const;
  // Rider k's velocity change for its proxy's change dv.
  Vec6 riderChange(std::size_t k, const Vec6& dv, double h) const;
  // Contact c of rider k (its proxy p, its change du, the proxy's dv): the force on the proxy, N.
  bf::Vec3 riderForce(const RiderContact& c, const Rider& q, const Proxy& p, const Vec6& du, const Vec6& dv,
                      double h) const;
  bf::Mat3 riderDamper(const RiderContact& c, const Rider& q, const Proxy& p, double h) const;
  // Makes all of proxy pi's rider contacts active and their tangential dampers whole again.
  void resetRiders(std::size_t pi);
  // Makes proxy pi's rider contacts push within Coulomb's limit at dv; whether any changed.
  bool decideRiders(std::size_t pi, const Vec6& dv, double h);
  // The riders' wrench on proxy pi at its change dv over a substep of h; then steps them
  // (their impulses accumulate).
  Vec6 stepRiders(std::size_t pi, const Vec6& dv, double h);
  // Steps proxy pi's riders under gravity alone (a substep the coupling does not move it).
  void freeRiders(std::size_t pi, double h);
  static void moveRider(Rider& q, const Vec6& du, double h);
  // Proxy pi's change of (linear, angular) velocity over a substep of h under the wrench `load`
  // (N, N m; gravity is added) and its supports, which it first makes push, within Coulomb's
  // limit, at that change (their `active` and `tangent`).
  Vec6 supportedChange(std::size_t pi, const Vec6& load, double h);
  // The active supports' wrench on proxy pi at its velocity change dv over a substep of h.
  Vec6 supportWrench(std::size_t pi, const Vec6& dv, double h) const;
  // Contact ic slides from the start tangential velocity vt (nodes minus rigid body, m/s) under
  // kinetic friction mu, its damper capped at cap (N s/m); false (and no slide) if vt is zero.
  static bool startSlide(ImplicitContact& ic, const bf::Vec3& vt, double mu, double cap);
  // Replaces contact ic's sliding damper by one of cf N s/m.
  static void setSlide(ImplicitContact& ic, double cf);
  bool implicitMode() const { return def_.integrator.type == bf::IntegratorType::Implicit; }
  // Whether `object` can move a fracture body it touches: an awake dynamic rigid body or a
  // moving kinematic one (not a static body, a kinematic one at rest or a sleeping one).
  static bool canMove(const btCollisionObject& object);
  // False for a sleeping `fem` against a rigid body that cannot move it (canMove): that contact
  // is left out. Otherwise true, and a sleeping `fem` is woken.
  static bool keepsAwake(bf::FemBody& fem, const Proxy& p);
  // Implicit: the node side's spring stiffness per unit node mass, 1/s^2: the explicit
  // coupling's at the explicit substep the body would need (its longest seen).
  double implicitKappa(const FractureBody* body) const;
  // A node candidate at signed distance startDistance (m) along startNormal; false if it is
  // not in contact, nor carried into contact within the substep h (s) by the start velocities.
  bool implicitNode(int candidate, Proxy& p, const bf::Vec3& startNormal, double startDistance, double h,
                    double kinetic);
  void implicitFace(const FaceCandidate& c, Proxy& p, const FaceHit& hit, double kinetic);
  // Implicit: a contact spring's stiffness, N/m, for a node (or face) of mass mNode (kg)
  // against proxy `proxy` with inverse effective mass invMassRigid (1/kg) there.
  double implicitStiffness(int proxy, const FractureBody* body, double mNode, double invMassRigid, int share) const;
  // Predicts each dynamic rigid body's end velocity by backward Euler under its implicit
  // contacts (the FEM nodes moving on at their start velocities), then writes the FEM's
  // external forces and Jacobian blocks.
  void writeImplicit(double h);
  // The same for body bi alone, from scratch (its forces, blocks and links), with the active
  // contacts only: for each eliminated rigid body decideUncapped, limitSlides, writeLink; then
  // writeSprings.
  // first: the substep's first write (predictSpeculative), not a rewrite after a solve.
  void writeImplicitBody(std::size_t bi, double h, bool first = false);
  // Eliminated proxy pi's speculative contacts that its own backward-Euler step (the FEM nodes
  // moving on at their start velocities, as limitSlides predicts) puts inside join the system
  // from the first solve; so a body landing or set down needs no second solve.
  void predictSpeculative(std::size_t pi, double h);
  // Proxy pi's backward-Euler velocity change over substep h under its active contacts and
  // supports, the FEM nodes moving on at their start velocities (limitSlides,
  // predictSpeculative); minv its inverse mass matrix, lu left holding I + minv hJ factorised.
  Vec6 predictedChange(std::size_t pi, double h, const Mat66& minv, Eigen::PartialPivLU<Mat66>& lu) const;
  // How deep an end state must put a speculative contact inside for it to join, m.
  double speculativeEntry(double h) const { return def_.contact.maxPushVelocity * h; }
  // Proxy pi's backward-Euler terms from its active contacts and supports over a substep of h:
  // hj = h sum J^T B J (+ the supports'), rhs = h sum J^T (-B vr0 - e) (+ the supports').
  void assembleRigid(std::size_t pi, double h, Mat66& hj, Vec6& rhs) const;
  // Which of held proxy pi's capped contacts push out their whole depth (ImplicitContact::uncapped).
  void decideUncapped(std::size_t pi, double h);
  // Proxy pi's sliding contacts' dampers from the friction limit at the predicted end state;
  // false if none of its contacts slides.
  bool limitSlides(std::size_t pi, double h);
  // Body bi's link eliminating proxy pi (S^-1, U, dv0: FemBody::externalRigidLinks).
  void writeLink(std::size_t bi, std::size_t pi, double h);
  // Body bi's active contact springs as external forces and Jacobian blocks.
  void writeSprings(std::size_t bi, double h);
  // An eliminated rigid body's change of (linear, angular) velocity over the substep at the
  // FEM's current (end) node velocities; zero if proxy pi is not eliminated.
  Vec6 linkVelocityChange(std::size_t pi) const;
  // Whether look-ahead contact ic pushes at the FEM's end state (rigid body's end velocity
  // change dv).
  bool pushesAtEnd(const ImplicitContact& ic, const Vec6& dv, double h) const;
  // The FEM side of contact ic at its nodes' current velocities (its node, or its face's point
  // by the contact's weights), m/s.
  bf::Vec3 contactVelocity(const ImplicitContact& ic) const;
  // Speculative contact ic's gap at the end state (negative: inside), the rigid body changing
  // its velocity by dv over substep h, m.
  double gapAtEnd(const ImplicitContact& ic, const Vec6& dv, double h) const;
  // Whether node candidate c at x (m) moving at vNode (m/s) comes inside proxy p within a
  // substep of h (s), both moving freely (p at its velocities and under gravity), sampled
  // along the substep.
  bool reachesInFreeFlight(const Candidate& c, const Proxy& p, const bf::Vec3& x, const bf::Vec3& vNode,
                           double h) const;

  // What a contact carries from tick to tick: a node (the other two nodes -1) or a face (its
  // three nodes) of a fracture body against a rigid object, with the primitive and probe for a
  // face (-1 for a node, and the probe -1 for a primitive without probes).
  using ContactKey = std::tuple<const FractureBody*, std::int32_t, std::int32_t, std::int32_t,
                                const btCollisionObject*, int, int>;
  struct ContactMemory {
    bool anchored = false;
    bf::Vec3 anchor{0, 0, 0};  // node contacts: Candidate::anchor
    double allowance = -1.0;   // explicit: Candidate::allowance, m
  };
  static ContactKey nodeKey(const FractureBody* body, std::int32_t node, const btCollisionObject* object) {
    return ContactKey{body, node, -1, -1, object, -1, -1};
  }
  static ContactKey faceKey(const FractureBody* body, const std::array<std::int32_t, 3>& nodes,
                            const btCollisionObject* object, int prim, int probe) {
    return ContactKey{body, nodes[0], nodes[1], nodes[2], object, prim, probe};
  }

  // Smallest signed distance of world point x to proxy p (its state now); false if none.
  // With penetrationOnly, primitives the point is certainly outside of are skipped (the
  // answer is the same whenever it is negative).
  bool distance(const Candidate& c, const Proxy& p, const bf::Vec3& x, double& d, bf::Vec3& n,
                bool penetrationOnly = false) const;
  int proxyFor(const btCollisionObject* object, double dt);
  static double inverseMassAt(const Proxy& p, const bf::Vec3& arm, const bf::Vec3& n);
  // The lightest node of face c (the force on node i is w_i f, so node i sees stiffness
  // w_i^2 k: the lightest node limits k), and the face's velocity at the hit's weights.
  static void faceMassAndVelocity(const bf::FemBody& fem, const FaceCandidate& c, const FaceHit& hit,
                                  double& mNode, bf::Vec3& vFace);
  // The Coulomb stick spring of node contact c (its anchor fixed in p's frame) for a node at x,
  // `arm` from p's centre of mass, moving at vRel relative to p, normal n, normal force fn,
  // spring k and damping damp: writes the tangential force to ft and returns true while it
  // sticks; past mu fn it slides at `kinetic` times that and the anchor moves with it.
  static bool stickFriction(Candidate& c, const Proxy& p, const bf::Vec3& x, const bf::Vec3& arm,
                            const bf::Vec3& n, const bf::Vec3& vRel, double fn, double k,
                            double damp, double kinetic, bf::Vec3& ft);

  btDiscreteDynamicsWorld& world_;
  FractureSystemDef def_;
  std::vector<FractureBody*> bodies_;
  std::map<const FractureBody*, std::unique_ptr<TetBroadphase>> broadphase_;
  // Per body of bodies_ (gather): its broadphase's TetBroadphase::surfaceFaces(), for faceHit.
  std::vector<const std::vector<std::uint8_t>*> surfaceFaces_;
  std::vector<Proxy> proxies_;
  std::map<const btCollisionObject*, int> proxyIndex_;  // lookup only, never iterated
  HullCache hulls_;  // the rigid shapes' hulls from substep to substep (shards': rebuilt only when changed)
  // The per-tick lists grow with the crack: their allocations are mapped in at once.
  bf::PopulatedVector<Candidate> candidates_;
  std::vector<Tri> tris_;
  bf::PopulatedVector<FaceCandidate> faces_;
  std::vector<std::int32_t> faceProbes_;  // probe indices of the face candidates (see there)
  std::vector<std::int32_t> scratchFaces_;
  // gather's reused buffers for the face probes: per surface face of the current body what
  // the probe test needs (computed once per gather, for the faces some query finds: several
  // rigid bodies' queries find the same faces), per face of the current query its centroid in
  // that rigid body's frame, and per probe of the current primitive its world point and spin.
  struct FaceGeometry {
    bf::Vec3 a{0, 0, 0}, n{0, 0, 0}, mid{0, 0, 0};  // first corner, unit normal, centroid (m)
    double radius = 0.0;      // centroid to the farthest corner, m
    double speed = 0.0;       // fastest corner, m/s
    double depthLimit = 0.0;  // owning tet's smallest altitude, m
  };
  bf::PopulatedVector<FaceGeometry> faceGeometry_;     // per surface face
  std::vector<std::uint64_t> faceStamp_;       // per surface face: geometryStamp_ when computed
  std::uint64_t geometryStamp_ = 0;            // one per body per gather
  std::vector<bf::Vec3> faceMidLocal_;         // per face of the current query, m
  std::vector<bf::Vec3> probeWorld_;  // m
  std::vector<double> probeSpin_;     // |w| times the probe's distance from the centre of mass, m/s
  std::map<ContactKey, ContactMemory> memory_;  // lookup only, never iterated for arithmetic
  std::vector<double> probeAllowance_;  // explicit only: per faceProbes_ entry, as Candidate::allowance, m
  std::vector<std::int32_t> scratchNodes_;
  std::vector<double> speed_;  // per node of the current body: |v|, m/s
  std::vector<const btCollisionObject*> scratchObjects_;
  std::vector<std::uint8_t> hadForces_;
  bf::PopulatedVector<ImplicitContact> implicit_;
  // implicit_ grouped by proxy (writeImplicit): proxy pi's contacts are implicit_[contactOrder_[k]]
  // for k in [contactBegin_[pi], contactBegin_[pi + 1]).
  std::vector<int> contactOrder_, contactBegin_, groupNext_;
  struct ContactRange {
    const int* first;
    const int* last;
    const int* begin() const { return first; }
    const int* end() const { return last; }
    std::size_t size() const { return static_cast<std::size_t>(last - first); }
    int operator[](std::size_t k) const { return first[k]; }
  };
  ContactRange contactsOf(std::size_t pi) const {
    return {contactOrder_.data() + contactBegin_[pi], contactOrder_.data() + contactBegin_[pi + 1]};
  }
  std::vector<Support> supports_;
  std::vector<int> supportBegin_;  // per proxy, and one past the last
  std::vector<Support> foundSupports_;  // gatherSupports' scratch: in manifold order,
  std::vector<int> foundProxy_, foundOrder_;  // their proxies, and their order by proxy
  // Implicit, per proxy: index of its FemBody::externalRigidLinks entry (-1 none), the body
  // index it links to (-1 several, -2 none), its velocity change after the substep.
  std::vector<int> linkOf_, linkBody_;
  std::vector<std::size_t> linksUsed_;  // per body: externalRigidLinks entries written
  double hImplicit_ = 0.0;             // the implicit substep being written, s
  std::vector<Vec6> linkDv_;
  std::vector<std::int32_t> slot_;  // per node: its block in the link being written, -1 none
  std::map<const FractureBody*, double> explicitStep_;  // lookup only: longest explicit substep seen, s
  int active_ = 0;
  double hStiffness_ = 0.0;  // longest substep seen: sets the contact springs (see beforeSubstep)
  // Until the first substep after gather() has run: the FEM takes the Bullet substep in one
  // implicit substep, so its start state is the gathered one (Candidate::distance).
  bool gatheredState_ = false;
};

BF_BULLET_END
