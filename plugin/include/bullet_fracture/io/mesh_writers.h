#pragma once
/// \file mesh_writers.h
/// Output for viewers: surface triangles as OBJ and PLY, the volume mesh as VTK XML
/// UnstructuredGrid (.vtu) with per-element and per-node fields, and a ParaView .pvd series.
/// Every error (a file that cannot be written) is a bf::Error naming the path.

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
void writeObj(const std::string& path, const Points& positions, const std::vector<Tri>& faces,
              const std::string& group = "surface");

/// Triangle surface as ASCII PLY (vertex x y z as double, face vertex_indices).
void writePly(const std::string& path, const Points& positions, const std::vector<Tri>& faces);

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
