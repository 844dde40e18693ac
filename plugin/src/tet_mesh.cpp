#include "bullet_fracture/tet_mesh.h"

#include <algorithm>
#include <utility>
#include <array>
#include <cmath>
#include <sstream>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/error.h"
#include "boundary_faces.h"
#include "grow.h"

namespace bf {

MeshCheck prepareMesh(TetMesh& mesh, const std::string& source, double degenerateRelativeVolume) {
  MeshCheck check;
  const int n = mesh.nodeCount();
  if (mesh.tets.empty()) throw Error(source + ": the mesh has no tetrahedra");
  if (!mesh.physicalTag.empty() && mesh.physicalTag.size() != mesh.tets.size())
    throw Error(source + ": physical tag count does not match the tet count");
  for (int i = 0; i < n; ++i) {
    if (!allFinite(mesh.nodes.col(i))) {
      std::ostringstream s;
      s << source << ": node " << i + 1 << " has a coordinate that is not a finite number";
      throw Error(s.str());
    }
  }
  // Regular tet of edge a has volume a^3 / (6 sqrt 2).
  const double regular = 1.0 / (6.0 * std::sqrt(2.0));
  for (std::size_t e = 0; e < mesh.tets.size(); ++e) {
    Tet& t = mesh.tets[e];
    for (int k = 0; k < 4; ++k) {
      if (t[k] < 0 || t[k] >= n) {
        std::ostringstream s;
        s << source << ": element " << e + 1 << " refers to node " << t[k] + 1
          << ", outside 1.." << n;
        throw Error(s.str());
      }
      for (int j = 0; j < k; ++j)
        if (t[j] == t[k]) {
          std::ostringstream s;
          s << source << ": element " << e + 1 << " repeats node " << t[k] + 1;
          throw Error(s.str());
        }
    }
    const Vec3 x0 = mesh.nodes.col(t[0]), x1 = mesh.nodes.col(t[1]), x2 = mesh.nodes.col(t[2]),
               x3 = mesh.nodes.col(t[3]);
    const double v = kernels::signedVolume(x0, x1, x2, x3);
    const double meanEdge = ((x1 - x0).norm() + (x2 - x0).norm() + (x3 - x0).norm() +
                             (x2 - x1).norm() + (x3 - x1).norm() + (x3 - x2).norm()) /
                            6.0;
    const double relative = std::abs(v) / (regular * meanEdge * meanEdge * meanEdge);
    if (!(relative >= degenerateRelativeVolume)) {
      std::ostringstream s;
      s << source << ": element " << e + 1 << " is degenerate (volume " << v
        << " m^3, relative volume " << relative << " below " << degenerateRelativeVolume << ")";
      throw Error(s.str());
    }
    if (v < 0.0) {
      std::swap(t[2], t[3]);
      ++check.reoriented;
    }
  }
  return check;
}

namespace detail {

void boundaryFacesOwned(const std::vector<Tet>& tets, BoundaryFaceScratch& scratch,
                        std::vector<BoundaryFace>& out) {
  // Faces opposite corners 0..3, wound so the normal points out of a positive tet.
  static constexpr int kFace[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  // A face is on the boundary when no other tet has the same three nodes. The faces are
  // bucketed by their smallest node (a counting sort) and each bucket, a dozen or so faces,
  // sorted by the other two and the element: the order of one sort of every face by (sorted
  // nodes, element), at a fraction of its cost (a fracture pass rebuilds the surface).
  using Entry = BoundaryFaceScratch::Entry;
  std::int32_t nodes = 0;
  for (const Tet& t : tets)
    for (std::int32_t v : t) nodes = std::max(nodes, v + 1);
  std::vector<std::int32_t>& start = scratch.start;
  start.assign(static_cast<std::size_t>(nodes) + 1, 0);
  // Three nodes in ascending order, by a sorting network (std::sort's set-up dominated it).
  const auto sorted = [](const Tri& tri) {
    std::int32_t a = tri[0], b = tri[1], c = tri[2];
    if (a > b) std::swap(a, b);
    if (b > c) std::swap(b, c);
    if (a > b) std::swap(a, b);
    return std::array<std::int32_t, 3>{a, b, c};
  };
  for (const Tet& t : tets)
    for (const auto& f : kFace) ++start[static_cast<std::size_t>(std::min(t[f[0]], std::min(t[f[1]], t[f[2]]))) + 1];
  for (std::size_t v = 0; v < static_cast<std::size_t>(nodes); ++v) start[v + 1] += start[v];
  std::vector<Entry>& all = scratch.all;
  growAssign(all, tets.size() * 4, Entry{});  // every entry is written below
  std::vector<std::int32_t>& fill = scratch.fill;
  fill.assign(start.begin(), start.end() - 1);
  for (std::size_t e = 0; e < tets.size(); ++e) {
    const Tet& t = tets[e];
    for (int k = 0; k < 4; ++k) {
      Entry en;
      en.face.tri = {t[kFace[k][0]], t[kFace[k][1]], t[kFace[k][2]]};
      en.face.element = static_cast<std::int32_t>(e);
      en.face.slot = k;
      const std::array<std::int32_t, 3> key = sorted(en.face.tri);
      en.mid = key[1];
      en.max = key[2];
      all[static_cast<std::size_t>(fill[static_cast<std::size_t>(key[0])]++)] = en;
    }
  }
  out.clear();
  for (std::size_t v = 0; v < static_cast<std::size_t>(nodes); ++v) {
    const auto b = all.begin() + start[v], end = all.begin() + start[v + 1];
    std::sort(b, end, [](const Entry& x, const Entry& y) {
      if (x.mid != y.mid) return x.mid < y.mid;
      if (x.max != y.max) return x.max < y.max;
      return x.face.element < y.face.element;
    });
    for (auto i = b; i != end;) {
      auto j = i + 1;
      while (j != end && j->mid == i->mid && j->max == i->max) ++j;
      if (j - i == 1) out.push_back(i->face);
      i = j;
    }
  }
}

}  // namespace detail

std::vector<BoundaryFace> boundaryFacesOwned(const std::vector<Tet>& tets) {
  detail::BoundaryFaceScratch scratch;
  std::vector<BoundaryFace> out;
  detail::boundaryFacesOwned(tets, scratch, out);
  return out;
}

std::vector<Tri> boundaryFaces(const std::vector<Tet>& tets) {
  std::vector<Tri> out;
  for (const BoundaryFace& f : boundaryFacesOwned(tets)) out.push_back(f.tri);
  return out;
}

MeshStats meshStats(const TetMesh& mesh) {
  MeshStats st;
  st.nodes = mesh.nodeCount();
  st.tets = mesh.tetCount();
  st.minQuality = mesh.tets.empty() ? 0.0 : 1.0;
  for (const Tet& t : mesh.tets) {
    const Vec3 x0 = mesh.nodes.col(t[0]), x1 = mesh.nodes.col(t[1]), x2 = mesh.nodes.col(t[2]),
               x3 = mesh.nodes.col(t[3]);
    st.volume += kernels::signedVolume(x0, x1, x2, x3);
    st.minQuality = std::min(st.minQuality, kernels::tetQuality(x0, x1, x2, x3));
  }
  st.surfaceTriangles = static_cast<int>(boundaryFaces(mesh.tets).size());
  return st;
}

TetMesh makeBoxMesh(const Vec3& size, const std::array<int, 3>& cells) {
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(size[a]) || !(size[a] > 0.0)) {
      std::ostringstream s;
      s << "mesh.box.size[" << a << "]: must be a positive length in metres (got " << size[a]
        << ")";
      throw Error(s.str());
    }
    if (cells[a] < 1 || cells[a] > 4096) {
      std::ostringstream s;
      s << "mesh.box.cells[" << a << "]: must be an integer from 1 to 4096 (got " << cells[a]
        << ")";
      throw Error(s.str());
    }
  }
  const int nx = cells[0] + 1, ny = cells[1] + 1, nz = cells[2] + 1;
  TetMesh m;
  m.nodes.resize(3, static_cast<Eigen::Index>(nx) * ny * nz);
  auto id = [&](int i, int j, int k) { return (k * ny + j) * nx + i; };
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i)
        m.nodes.col(id(i, j, k)) = Vec3(size[0] * (double(i) / cells[0] - 0.5),
                                        size[1] * (double(j) / cells[1] - 0.5),
                                        size[2] * (double(k) / cells[2] - 0.5));
  static constexpr int kPerm[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2},
                                      {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  m.tets.reserve(static_cast<std::size_t>(cells[0]) * cells[1] * cells[2] * 6);
  for (int k = 0; k < cells[2]; ++k)
    for (int j = 0; j < cells[1]; ++j)
      for (int i = 0; i < cells[0]; ++i)
        for (const auto& p : kPerm) {
          std::array<int, 3> c = {i, j, k};
          Tet t;
          t[0] = id(c[0], c[1], c[2]);
          ++c[p[0]];
          t[1] = id(c[0], c[1], c[2]);
          ++c[p[1]];
          t[2] = id(c[0], c[1], c[2]);
          ++c[p[2]];
          t[3] = id(c[0], c[1], c[2]);
          const double v = kernels::signedVolume(m.nodes.col(t[0]), m.nodes.col(t[1]),
                                                 m.nodes.col(t[2]), m.nodes.col(t[3]));
          if (v < 0.0) std::swap(t[2], t[3]);
          m.tets.push_back(t);
        }
  return m;
}

}  // namespace bf
