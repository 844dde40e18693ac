#pragma once
/// \file mesh_readers.h
/// Tetrahedral mesh files: Gmsh MSH 2.2 and 4.1 (ASCII) and TetGen .node/.ele. Readers return
/// the mesh as stored (0-based indices); run bf::prepareMesh() on it to check and orient it.
/// Every error is a bf::Error whose message starts "<path>:<line>: ".

#include <string>

#include "bullet_fracture/tet_mesh.h"

namespace bf::io {

/// Reads by extension: ".msh" -> readGmsh, ".node" or ".ele" -> readTetGen.
TetMesh readMeshFile(const std::string& path);

/// Gmsh MSH 2.2 or 4.1, ASCII. 4-node tetrahedra (type 4) are read; other known element types
/// are skipped; physical groups become TetMesh::physicalTag. Binary files, unknown element
/// types, truncated sections, wrong counts, bad node references and non-finite coordinates are
/// errors naming the line.
TetMesh readGmsh(const std::string& path);

/// TetGen pair `base.node` + `base.ele` (given either path). Numbering may start at 0 or 1
/// (taken from the first node's index). Comments (#) and blank lines are allowed.
TetMesh readTetGen(const std::string& nodeOrElePath);

/// Runs the `gmsh` command on a CSG `.geo` file with maximum element size `size` (metres) and
/// reads the result. The temporary .msh is written into `workDir`. Throws bf::Error with gmsh's
/// exit status if it fails or is missing.
TetMesh meshGeoWithGmsh(const std::string& geoPath, double size, const std::string& workDir);

}  // namespace bf::io
