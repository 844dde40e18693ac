#pragma once
/// \file run.h
/// Runs a SceneDef headless: builds the world, steps it frame by frame, writes meshes and a
/// summary. What `fracture-sim run` does, callable in-process for tests.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bullet_fracture/tet_mesh.h"
#include "bullet_fracture/types.h"
#include "bullet_fracture/world.h"
#include "scene/mesh_cache.h"
#include "scene/scene.h"

namespace bf::scene {

/// How runScene() behaves apart from the scene itself.
struct RunOptions {
  bool progress = true;    ///< progress line on stderr (only if stderr is a terminal)
  bool writeFiles = true;  ///< write meshes, .pvd and summary.json into the output folder
  /// PNG frames and the contact sheet (with writeFiles, and only if the scene's output.images
  /// is true too); `fracture-sim run --no-images` clears it.
  bool images = true;
  /// Folder where meshes made from `geo` sources are cached (scene/mesh_cache.h);
  /// `fracture-sim run --mesh-cache DIR` sets it.
  std::string meshCache = defaultMeshCacheDir();
};

/// Final numbers of one body.
struct BodySummary {
  std::string name;               ///< body name
  int nodes = 0;                  ///< node count
  int tets = 0;                   ///< tet count
  double mass = 0.0;              ///< total mass, kg
  Vec3 centroid{0.0, 0.0, 0.0};   ///< centre of mass, metres
  Vec3 velocity{0.0, 0.0, 0.0};   ///< momentum / mass, m/s
  double minQuality = 0.0;        ///< smallest tet quality
  int inverted = 0;               ///< tets with det F <= 0 (-1 after a NaN: unknown)
  int pieces = 1;                 ///< connected pieces (FemBody::pieceCount())
  long fractureEvents = 0;        ///< node splits so far (FractureStats::events)
  long elementsSplit = 0;         ///< element bisections so far (FractureStats::elementsSplit)
  long fracturePasses = 0;        ///< fracture passes run (FractureStats::passes)
  long fractureRejected = 0;      ///< splits refused by the quality floor (FractureStats::rejected)
  long fractureCandidates = 0;    ///< separation tensors evaluated (FractureStats::candidates)
  bool plastic = false;           ///< whether the body flows plastically (FemBody::isPlastic())
  double plasticStrainMax = 0.0;  ///< largest |eps_p| over its elements, dimensionless
  long plasticFlows = 0;          ///< element updates that flowed (FemBody::plasticFlows())
};

/// Final state of one of the scene's Bullet rigid bodies.
struct RigidSummary {
  std::string name;               ///< rigid body name
  Vec3 position{0.0, 0.0, 0.0};   ///< centre of mass (the shape origin), metres
  Vec3 velocity{0.0, 0.0, 0.0};   ///< m/s
};

/// One connected piece of a body at the end of the run.
struct PieceSummary {
  std::string body;               ///< name of the body it belongs to
  int tets = 0;                   ///< element count
  double mass = 0.0;              ///< kg
  Vec3 centroid{0.0, 0.0, 0.0};   ///< centre of mass, metres (NaN after a NaN stop)
  Vec3 velocity{0.0, 0.0, 0.0};   ///< momentum / mass, m/s (NaN after a NaN stop)
  Vec3 restCentroid{0.0, 0.0, 0.0};  ///< centre of mass at rest, metres, the body's own frame
};

/// One rigid shard (a piece handed to Bullet) at the end of the run.
struct ShardSummary {
  std::string body;               ///< name of the body it came from
  double mass = 0.0;              ///< kg
  Vec3 centroid{0.0, 0.0, 0.0};   ///< centre of mass, metres
  Vec3 velocity{0.0, 0.0, 0.0};   ///< m/s
  Vec3 restCentroid{0.0, 0.0, 0.0};  ///< where it was in the body at rest, metres, body frame
};

/// What a run did and where it ended. World quantities are sums (or minima) over bodies.
/// Energies, qualities and motion are NaN when the run stopped on a NaN.
struct RunSummary {
  int nodesInitial = 0;            ///< nodes at the start
  int tetsInitial = 0;             ///< tets at the start
  int nodesFinal = 0;              ///< nodes at the end
  int tetsFinal = 0;               ///< tets at the end
  double massInitial = 0.0;        ///< total mass at the start, kg
  double massFinal = 0.0;          ///< total mass at the end, kg
  Vec3 linearMomentumFinal{0.0, 0.0, 0.0};  ///< total momentum, kg m/s
  double kineticEnergyFinal = 0.0;  ///< joules
  double elasticEnergyFinal = 0.0;  ///< joules
  std::int64_t steps = 0;          ///< substeps taken
  double substep = 0.0;            ///< substep length the world used, seconds
  int frames = 0;                  ///< frames requested (round(duration * fps))
  int framesDone = 0;              ///< frames simulated (less than frames after a NaN)
  int framesWritten = 0;           ///< frames whose meshes were written
  double simTime = 0.0;            ///< simulated time reached, seconds
  double wallTime = 0.0;           ///< wall-clock time of the run, seconds
  bool nanDetected = false;        ///< a position or velocity became non-finite
  int nanFrame = -1;               ///< frame at whose end it was found, or -1
  double minQualityFinal = 0.0;    ///< smallest tet quality over all bodies
  int invertedTetsFinal = 0;       ///< inverted tets over all bodies (-1 after a NaN)
  double lowestPointFinal = 0.0;   ///< lowest y of any node, metres
  std::uint64_t stateHash = 0;     ///< stateHash() of the final world
  int piecesFinal = 0;             ///< connected pieces over all bodies
  long fractureEvents = 0;         ///< node splits over all bodies
  long elementsSplit = 0;          ///< element bisections over all bodies
  long fracturePasses = 0;         ///< fracture passes over all bodies
  long contactPasses = 0;          ///< substeps that ran the FEM-FEM contact (FemContactStats)
  long contactPairsTested = 0;     ///< tet pairs whose overlap was computed
  long contactPairs = 0;           ///< tet pairs found overlapping
  std::vector<BodySummary> bodies; ///< per body, in scene order
  /// Bullet path only (scenes with rigid_bodies; otherwise 0, empty, and the FEM momentum):
  int rigidShards = 0;             ///< pieces of FEM bodies handed to Bullet as rigid bodies
  Vec3 linearMomentumTotalInitial{0.0, 0.0, 0.0};  ///< FEM plus dynamic rigid bodies, kg m/s
  Vec3 linearMomentumTotalFinal{0.0, 0.0, 0.0};    ///< same at the end (shards included)
  std::vector<RigidSummary> rigidBodies;  ///< the scene's rigid bodies, in scene order
  std::vector<PieceSummary> pieces;  ///< every piece, body by body in scene order, then piece id
  std::vector<ShardSummary> shards;  ///< Bullet path: every rigid shard, in creation order
};

/// summary.json content: the RunSummary under snake_case keys (non-finite numbers and unknown
/// counts as null, state_hash as a 16-digit hex string).
nlohmann::json summaryToJson(const RunSummary& s);

/// FNV-1a 64 over the raw bytes of every body's positions, then velocities, in body order:
/// equal hashes mean bit-identical states.
std::uint64_t stateHash(const World& world);

/// Makes the mesh of a body (in its own frame). Geo sources are meshed by gmsh once and cached
/// in `meshCache` (scene/mesh_cache.h), which is created if needed. Throws bf::Error naming the
/// file.
TetMesh loadMesh(const MeshSource& source, const std::string& meshCache);

/// A world with every body of the scene added (gmsh meshes cached in `meshCache`).
std::unique_ptr<World> buildWorld(const SceneDef& scene, const std::string& meshCache);

/// Runs the scene: frame 0, then round(duration * fps) steps of 1/fps seconds. A scene without
/// rigid_bodies steps a bf::World (World::step(1/fps) per frame). A scene with rigid_bodies
/// runs in a double-precision btDiscreteDynamicsWorld with a bf::bullet::FractureSystem
/// (stepSimulation(1/fps, ..., bullet.substep) per frame): the FEM bodies are fracture bodies,
/// the ground a btStaticPlaneShape, and state_hash also covers the rigid bodies. With
/// writeFiles, writes into `outDir` (created if needed) per body `<name>_<frame:05d>.obj|ply|vtu`
/// every output.everyFrames frames plus frame 0 and the last frame, `<name>.pvd` indexing the
/// .vtu files, and summary.json (also after a NaN stop); with images (and output.images) also
/// `frames/frame_<frame:05d>.png` at the same frames and `contact_sheet.png` at the end (see
/// Pictures). Pictures are output only: the state and state_hash do not depend on them. Stops
/// at the first frame that ends
/// with a non-finite position or velocity (nanDetected). Throws bf::Error for bad meshes,
/// unwritable files or a step exceeding the substep limit (summary.json is still written).
RunSummary runScene(const SceneDef& scene, const std::string& outDir, const RunOptions& options);

}  // namespace bf::scene
