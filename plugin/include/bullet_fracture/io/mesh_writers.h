#pragma once
/// \file mesh_writers.h
/// Output for viewers: surface triangles as OBJ and PLY, the volume mesh as VTK XML
/// UnstructuredGrid (.vtu) with per-element and per-node fields, and a ParaView .pvd series.
/// Every error (a file that cannot be written) is a bf::Error naming the path.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "bullet_fracture/types.h"

namespace bf::io {

/// Named data attached to cells or points: `components` numbers per item, item-major.
struct Field {
  std::string name;            ///< field name shown in ParaView
  int components = 1;          ///< 1 (scalar) or 3 (vector), etc.
  std::vector<double> values;  ///< components x items values, item-major
};

/// Triangle surface as Wavefront OBJ (1-based "v" and "f" lines), `group` as an "o"/"g" name.
/// With `crackFlags` (one per face, 0 = original surface, 1 = crack face; size checked) the
/// faces are split into two groups so a renderer can shade fresh fracture surfaces apart:
/// "g surface" + "usemtl surface" with the flag-0 faces, then "g crack" + "usemtl crack" with
/// the flag-1 faces (each in input order; an empty group is left out), and `group` is only the
/// "o" name. A non-empty `mtllib` adds "mtllib <mtllib>" (a file name relative to the OBJ, e.g.
/// one written by writeCrackMtl()); without it the usemtl names are still written.
void writeObj(const std::string& path, const Points& positions, const std::vector<Tri>& faces,
              const std::string& group = "surface",
              const std::vector<std::uint8_t>* crackFlags = nullptr,
              const std::string& mtllib = "");

/// The material library the crack-flagged OBJ refers to: "surface" (light grey) and "crack"
/// (orange-red, so fresh fracture surfaces stand out), diffuse colours only.
void writeCrackMtl(const std::string& path);

/// Triangle surface as ASCII PLY (vertex x y z as double, face vertex_indices). With
/// `crackFlags` (one per face, size checked) each face also gets a `property uchar crack`
/// (1 = crack face, 0 = original surface).
void writePly(const std::string& path, const Points& positions, const std::vector<Tri>& faces,
              const std::vector<std::uint8_t>* crackFlags = nullptr);

/// Volume mesh as VTK XML UnstructuredGrid, ASCII, cell type 10 (VTK_TETRA), with cell fields
/// (one item per tet) and point fields (one item per node). Field sizes are checked.
void writeVtu(const std::string& path, const Points& positions, const std::vector<Tet>& tets,
              const std::vector<Field>& cellFields = {},
              const std::vector<Field>& pointFields = {});

/// A ParaView time series: collects (time, file) pairs and writes the .pvd index.
class PvdSeries {
 public:
  /// \param path the .pvd file to write; datasets are referenced relative to its folder
  explicit PvdSeries(std::string path);
  /// Adds a dataset at simulated time `time` (seconds), `file` relative to the .pvd's folder.
  void add(double time, const std::string& file);
  /// Writes (or rewrites) the .pvd file with every dataset added so far.
  void write() const;

 private:
  std::string path_;
  std::vector<std::pair<double, std::string>> entries_;
};

}  // namespace bf::io
