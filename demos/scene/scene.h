#pragma once
/// \file scene.h
/// The JSON scene format of `fracture-sim` (documented key by key in demos/scene_format.md):
/// parsed and fully validated into a SceneDef before anything is simulated, so a typo or a bad
/// value fails at once with a bf::Error naming the key path ("bodies[0].material.mu: ...").

#include <array>
#include <string>
#include <vector>

#include "bullet_fracture/body_def.h"
#include "bullet_fracture/types.h"
#include "bullet_fracture/world_def.h"

namespace bf::scene {

/// Where a body's tetrahedral mesh comes from.
struct MeshSource {
  /// The three kinds of `mesh` in a scene.
  enum class Kind {
    Box,   ///< structured box from bf::makeBoxMesh
    File,  ///< a Gmsh .msh or TetGen .node/.ele file
    Geo,   ///< a Gmsh .geo CSG file meshed by the gmsh command
  };
  Kind kind = Kind::Box;                 ///< which of the fields below apply
  Vec3 boxSize{1.0, 1.0, 1.0};           ///< Box: edge lengths, metres
  std::array<int, 3> boxCells{1, 1, 1};  ///< Box: cells along x, y, z (each >= 1)
  std::string path;                      ///< File/Geo: path, already resolved against sceneDir
  double geoSize = 0.0;                  ///< Geo: maximum element size, metres (> 0)
};

/// One body of a scene: its mesh (in its own frame) and its settings (name, material,
/// placement, initial motion, constraints).
struct SceneBody {
  MeshSource mesh;  ///< mesh source
  BodyDef def;      ///< body settings; def.name is unique in the scene and file-name safe
};

/// What the runner writes besides summary.json.
struct OutputDef {
  int everyFrames = 1;  ///< write meshes every this many frames (>= 1), plus frame 0 and the last
  bool obj = true;      ///< surface as Wavefront OBJ
  bool ply = false;     ///< surface as ASCII PLY
  bool vtu = true;      ///< volume mesh with fields as VTK XML (.vtu), indexed by a .pvd
};

/// A whole scene: how long, how finely sampled, the world settings and the bodies.
struct SceneDef {
  double duration = 1.0;           ///< simulated time, seconds (> 0)
  int fps = 60;                    ///< frames per simulated second (World::step(1/fps) per frame)
  WorldDef world = defaultWorldDef();  ///< gravity, ground, integrator (validated)
  std::vector<SceneBody> bodies;   ///< at least one body, in scene order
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
