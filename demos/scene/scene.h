#pragma once
/// \file scene.h
/// The JSON scene format of `fracture-sim` (documented key by key in demos/scene_format.md):
/// parsed and fully validated into a SceneDef before anything is simulated, so a typo or a bad
/// value fails at once with a bf::Error naming the key path ("bodies[0].material.mu: ...").

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "bullet_fracture/body_def.h"
#include "bullet_fracture/types.h"
#include "bullet_fracture/world_def.h"
#include "render/camera.h"

namespace bf::scene {

/// Where a body's tetrahedral mesh comes from.
struct MeshSource {
  /// The kinds of `mesh` in a scene.
  enum class Kind {
    Box,      ///< structured box from bf::makeBoxMesh
    File,     ///< a Gmsh .msh or TetGen .node/.ele file
    Geo,      ///< a Gmsh .geo CSG file meshed by the gmsh command
    Surface,  ///< a closed OFF surface meshed by gmsh, optionally hollowed (hollow_mesh.h)
  };
  Kind kind = Kind::Box;                 ///< which of the fields below apply
  Vec3 boxSize{1.0, 1.0, 1.0};           ///< Box: edge lengths, metres
  std::array<int, 3> boxCells{1, 1, 1};  ///< Box: cells along x, y, z (each >= 1)
  std::string path;                      ///< File/Geo/Surface: path, already resolved against
                                         ///< sceneDir (Surface: or a `cgal:` name as given)
  double geoSize = 0.0;                  ///< Geo/Surface: maximum element size, metres (> 0)
  double hollow = 0.0;                   ///< Surface: wall thickness, metres; 0 = solid
  double surfaceScale = 1.0;             ///< Surface: scale factor applied to the surface (> 0)
};

/// One body of a scene: its mesh (in its own frame) and its settings (name, material,
/// placement, initial motion, constraints).
struct SceneBody {
  MeshSource mesh;  ///< mesh source
  BodyDef def;      ///< body settings; def.name is unique in the scene and file-name safe
  /// Contact with Bullet rigid bodies (scenes with rigid_bodies only; the defaults are those of
  /// bf::bullet::defaultFractureBodyDef()): Coulomb friction (>= 0) and restitution [0, 1].
  double friction = 0.5;
  double restitution = 0.0;  ///< see friction
};

/// The collision shape of a Bullet rigid body of a scene.
struct RigidShapeDef {
  /// The shapes of `rigid_bodies[i].shape`.
  enum class Kind { Sphere, Box, Capsule, Cylinder, ConvexHull, Mesh };
  Kind kind = Kind::Sphere;              ///< which of the fields below apply
  double radius = 0.0;                   ///< Sphere, Capsule, Cylinder: metres (> 0)
  double halfHeight = 0.0;               ///< Capsule, Cylinder: half length along local y (> 0)
  Vec3 halfExtents{0.0, 0.0, 0.0};       ///< Box: half edge lengths, metres (> 0)
  std::vector<Vec3> points;              ///< ConvexHull: at least 4 points, local frame
  std::string path;                      ///< Mesh: Wavefront OBJ, resolved against sceneDir
};

/// One Bullet rigid body of a scene (stepped by Bullet; see runScene).
struct RigidBodyDef {
  std::string name;                           ///< unique among all bodies, file-name safe
  RigidShapeDef shape;                        ///< collision shape
  double mass = 1.0;                          ///< kg; 0 = static (a Mesh must be static)
  Vec3 position{0.0, 0.0, 0.0};               ///< world position of the shape origin, metres
  Mat3 rotation = Mat3::Identity();           ///< from rotation_deg (as bodies use)
  Vec3 velocity{0.0, 0.0, 0.0};               ///< m/s
  Vec3 angularVelocity{0.0, 0.0, 0.0};        ///< rad/s
  double friction = 0.5;                      ///< Bullet friction (>= 0)
  double restitution = 0.0;                   ///< Bullet restitution [0, 1]
};

/// A Bullet constraint on the scene's rigid bodies (`joints[i]`), made when the run starts.
struct JointDef {
  enum class Type {
    Point,  ///< ball and socket: btPoint2PointConstraint (the pivot stays common to both)
    Hinge,  ///< btHingeConstraint: the pivot common, rotation only about `axis`
  };
  Type type = Type::Point;       ///< which constraint
  int body = -1;                 ///< index into rigidBodies; a dynamic body (mass > 0)
  int other = -1;                ///< index into rigidBodies, or -1 for the world (fixed)
  Vec3 pivot{0.0, 0.0, 0.0};     ///< the common point, world frame at the start, metres
  Vec3 axis{0.0, 0.0, 1.0};      ///< Hinge: rotation axis, world frame at the start (unit)
};

/// A triangle mesh read from a Wavefront OBJ file (polygons fan-triangulated).
struct TriangleSoup {
  std::vector<Vec3> vertices;                ///< positions, metres
  std::vector<std::array<int, 3>> triangles;  ///< 0-based vertex indices
};

/// Reads the `v` and `f` lines of a Wavefront OBJ file (other lines are ignored; face
/// vertices may be "i", "i/t", "i//n", "i/t/n", negative = relative). Throws bf::Error
/// "<file>:<line>: ..." for a malformed line and "<file>: ..." for an unreadable or empty file.
TriangleSoup readObjTriangles(const std::string& path);

/// What the runner writes besides summary.json.
struct OutputDef {
  int everyFrames = 1;  ///< write meshes every this many frames (>= 1), plus frame 0 and the last
  bool obj = true;      ///< surface as Wavefront OBJ
  bool ply = false;     ///< surface as ASCII PLY
  bool vtu = true;      ///< volume mesh with fields as VTK XML (.vtu), indexed by a .pvd
  bool images = true;   ///< PNG of every written frame and the contact sheet (output.images)
  int imageWidth = 640;   ///< picture width, pixels, [16, 4096] (output.image_size[0])
  int imageHeight = 480;  ///< picture height, pixels, [16, 4096] (output.image_size[1])
  /// Frames on the contact sheet, evenly spaced from the first to the last, [0, 32]; 0 = no
  /// sheet (output.contact_sheet_frames).
  int contactSheetFrames = 6;
  /// output.camera (validated); empty = automatic framing of frame 0 (render::autoCamera).
  std::optional<render::Camera> camera;
};

/// bullet.shards: the rigid hand-off's settings a scene overrides (bf::bullet::ShardDef,
/// validated there as well); an empty field keeps ShardDef's default.
struct ShardSettings {
  std::optional<bool> enabled;                     ///< false: every piece stays a FEM body
  std::optional<int> maxTets;                      ///< a piece under this many tets becomes rigid (>= 0)
  std::optional<double> settleEnergy;              ///< elastic energy per mass of a settled piece, J/kg (>= 0)
  std::optional<double> settleTime;                ///< how long it must stay settled, seconds (>= 0)
  std::optional<double> convexity;                 ///< hull volume fraction of a one-hull shard, (0, 1]
  std::optional<int> tetsPerPart;                  ///< tets per convex part of a compound (>= 1)
  std::optional<double> collisionMargin;           ///< Bullet collision margin, metres (>= 0)
  std::optional<double> linearDamping;             ///< Bullet damping, fraction per second, [0, 1]
  std::optional<double> angularDamping;            ///< Bullet damping, fraction per second, [0, 1]
  std::optional<double> linearSleepingThreshold;   ///< Bullet sleeping threshold, m/s (>= 0)
  std::optional<double> angularSleepingThreshold;  ///< Bullet sleeping threshold, rad/s (>= 0)
  std::optional<double> sleepSpeed;                ///< the shards' own sleep test, m/s (>= 0; 0 off)
  std::optional<double> sleepTime;                 ///< its time, seconds (> 0)
};

/// bullet.contact: the FEM-rigid coupling's settings a scene overrides
/// (bf::bullet::ContactDef, validated there as well); an empty field keeps its default.
struct CouplingSettings {
  std::optional<double> stiffness;       ///< fraction of the stiffest integrable spring, (0, 0.25]
  std::optional<double> kineticRatio;    ///< kinetic over static friction, (0, 1]
  std::optional<double> margin;          ///< candidate distance, metres (>= 0)
  std::optional<bool> lookAhead;         ///< implicit: one-sided springs beyond the margin
  std::optional<bool> speculative;       ///< implicit: one-sided springs within the margin
  std::optional<double> maxPushVelocity; ///< fastest push-out of an overlap, m/s (> 0)
  std::optional<double> supportDamping;  ///< hold by ground contacts, dimensionless (>= 0)
};

/// bullet.resting: a sleeping fracture body held in Bullet's solver (bf::bullet::RestingDef,
/// validated there as well); an empty field keeps its default.
struct RestingSettings {
  std::optional<bool> enabled;            ///< false: a sleeping body is never held
  std::optional<double> rollingFriction;  ///< rolling friction of the held contacts, metres (>= 0)
};

/// A whole scene: how long, how finely sampled, the world settings and the bodies.
struct SceneDef {
  double duration = 1.0;           ///< simulated time, seconds (> 0)
  int fps = 60;                    ///< frames per simulated second (World::step(1/fps) per frame)
  WorldDef world = defaultWorldDef();  ///< gravity, ground, integrator (validated)
  std::vector<SceneBody> bodies;   ///< FEM bodies in scene order (at least one unless rigid bodies)
  std::vector<RigidBodyDef> rigidBodies;  ///< Bullet rigid bodies; non-empty = Bullet path
  std::vector<JointDef> joints;    ///< Bullet constraints between rigid bodies or to the world
  double bulletSubstep = 1.0 / 240.0;     ///< Bullet's fixed substep, seconds (bullet.substep)
  ShardSettings shards;            ///< bullet.shards: the rigid hand-off's overrides
  CouplingSettings coupling;       ///< bullet.contact: the FEM-rigid coupling's overrides
  RestingSettings resting;         ///< bullet.resting: the held sleeping bodies' overrides
  /// bullet.multipoint_planes / multipoint_convex (FractureSystemDef); empty: the defaults.
  std::optional<bool> multipointPlanes, multipointConvex;
  OutputDef output;                ///< mesh output
  std::string sceneDir;            ///< folder relative mesh paths were resolved against

  /// Number of frames simulated: round(duration * fps), at least 1 (validated).
  int frameCount() const;
};

/// Parses and validates a scene from JSON text. Relative mesh paths are resolved against
/// `sceneDir` ("" = the working directory) and must exist. `//` and `/* */` comments are
/// allowed. Throws bf::Error naming the key path; JSON syntax errors read
/// "<source>: JSON parse error at byte N: ...".
SceneDef parseScene(const std::string& jsonText, const std::string& sceneDir,
                    const std::string& source = "scene");

/// Reads and parses a scene file; mesh paths are relative to the file's folder. Every error
/// message starts with "<path>: ".
SceneDef loadScene(const std::string& path);

/// Whether `name` is usable as a body name: non-empty, at most 64 characters, only ASCII
/// letters, digits, '_' and '-' (it becomes part of output file names).
bool isSafeName(const std::string& name);

}  // namespace bf::scene
