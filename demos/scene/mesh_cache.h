#pragma once
// Meshes made by external tools (gmsh), cached on disk so a scene meshes its CSG file once:
// the first run writes `<cache>/<stem>-<key>.msh`, later runs read it. The key is a hash of
// everything the mesh depends on (the input files' bytes, the element size, the tool's version),
// so editing the .geo file or the size makes a new entry and never reads a stale one.

#include <cstdint>
#include <functional>
#include <string>

#include "bullet_fracture/tet_mesh.h"

namespace bf::scene {

/// The default cache folder: `<build>/mesh_cache` of the build that made this program (the
/// README's commands build in `build/`).
std::string defaultMeshCacheDir();

/// FNV-1a 64 of a file's bytes mixed into `hash`. Throws bf::Error naming the file if it cannot
/// be read.
std::uint64_t hashFile(const std::string& path, std::uint64_t hash);

/// FNV-1a 64 of a string mixed into `hash`.
std::uint64_t hashText(const std::string& text, std::uint64_t hash);

/// The first line of `gmsh --version` ("" if gmsh cannot be run), part of every gmsh key.
std::string gmshVersion();

/// The mesh cached as `<cacheDir>/<stem>-<key as 16 hex digits>.msh`, or, if absent, the mesh
/// `make(workDir)` writes as the .msh file it returns, made in a fresh private folder under
/// `cacheDir` and moved into place atomically (so parallel runs never read half a file).
/// `made` (if given) is set to whether the mesh was made rather than read. Throws bf::Error.
TetMesh cachedMesh(const std::string& cacheDir, const std::string& stem, std::uint64_t key,
                   const std::function<std::string(const std::string& workDir)>& make,
                   bool* made = nullptr);

/// A Gmsh .geo file meshed with element size `size` metres (io::meshGeoWithGmsh), through the
/// cache in `cacheDir`. The key covers the .geo file, the size and gmsh's version.
TetMesh cachedGeoMesh(const std::string& geoPath, double size, const std::string& cacheDir,
                      bool* made = nullptr);

}  // namespace bf::scene
