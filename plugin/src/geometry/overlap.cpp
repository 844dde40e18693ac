// Overlap of convex cells by clipping a tetrahedron with half-spaces (overlap.h).
//
// The polyhedron is a vertex array plus face loops (vertex indices, counter-clockwise seen
// from outside), each face tagged with the cell whose boundary it lies on. Clipping by a plane
// classifies every vertex once (in, on within a round-off tolerance, or out), keeps the in and
// on vertices, makes one new vertex per edge that crosses strictly (shared by the two faces of
// the edge, and computed from the inside end so both faces would get the same bits), clips
// each face loop, and closes the cut with a cap face. The cap's edges come from the clipped
// faces (each contributes the segment between where its loop leaves the half-space and where
// it comes back), chained into a loop; if chaining fails in a degenerate configuration the
// cap's corners are ordered by angle instead. All storage is fixed-size on the stack.
#include "bullet_fracture/geometry/overlap.h"

#include <algorithm>
#include <array>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <string>

#include "bullet_fracture/error.h"

namespace bf::geometry {
namespace {

// A face's owner: 0..3 for the first cell's (the tet's) face opposite that corner, in the
// caller's corner numbering; kSecond + p for a cap made by the second cell's plane p.
constexpr std::uint8_t kSecond = 4;

template <int MaxFaces>
struct Polyhedron {
  static constexpr int kMaxVertices = 3 * MaxFaces;
  static constexpr int kMaxLoop = 8 * MaxFaces;
  static_assert(kMaxLoop < 32768, "face loops are stored as 16-bit indices");
  std::array<Vec3, kMaxVertices> v;
  std::array<std::int16_t, kMaxLoop> loop;
  std::array<std::int16_t, MaxFaces + 1> start;
  std::array<std::uint8_t, MaxFaces> owner;
  int nv = 0;
  int nf = 0;
};

[[noreturn]] void capacityExceeded(int maxFaces) {
  throw Error("overlap: the clipped polyhedron exceeds its capacity of " +
              std::to_string(maxFaces) + " faces (too many of the polytope's faces cut the tet)");
}

enum class Clip { kUnchanged, kClipped, kEmpty };

template <int M>
int addVertex(Polyhedron<M>& p, const Vec3& x) {
  if (p.nv >= Polyhedron<M>::kMaxVertices) capacityExceeded(M);
  p.v[p.nv] = x;
  return p.nv++;
}

template <int M>
void addLoopEntry(Polyhedron<M>& p, int& n, int vertex) {
  if (n >= Polyhedron<M>::kMaxLoop) capacityExceeded(M);
  p.loop[n++] = static_cast<std::int16_t>(vertex);
}

// Keeps the part of `in` with n . x - c <= 0, into `out`.
template <int M>
Clip clip(const Polyhedron<M>& in, const Vec3& n, double c, std::uint8_t capOwner,
          Polyhedron<M>& out) {
  using P = Polyhedron<M>;
  std::array<double, P::kMaxVertices> d;
  std::array<std::int8_t, P::kMaxVertices> cls;
  std::array<std::int16_t, P::kMaxVertices> map;
  double scale = std::abs(c);
  for (int i = 0; i < in.nv; ++i) scale = std::max(scale, in.v[i].cwiseAbs().maxCoeff());
  // A vertex within the round-off of n . x - c of the plane counts as on it.
  const double tol = 4.0 * DBL_EPSILON * scale;
  bool anyIn = false, anyOut = false;
  for (int i = 0; i < in.nv; ++i) {
    d[i] = n.dot(in.v[i]) - c;
    cls[i] = d[i] > tol ? 1 : (d[i] < -tol ? -1 : 0);
    anyIn = anyIn || cls[i] < 0;
    anyOut = anyOut || cls[i] > 0;
  }
  if (!anyOut) return Clip::kUnchanged;
  if (!anyIn) return Clip::kEmpty;

  out.nv = 0;
  out.nf = 0;
  for (int i = 0; i < in.nv; ++i) map[i] = cls[i] <= 0 ? addVertex(out, in.v[i]) : -1;

  // Strictly crossing edges, each with its new vertex.
  std::array<std::int16_t, P::kMaxVertices> crossLo, crossHi, crossV;
  int nCross = 0;
  auto crossing = [&](int a, int b) -> int {
    const int lo = std::min(a, b), hi = std::max(a, b);
    for (int k = 0; k < nCross; ++k)
      if (crossLo[k] == lo && crossHi[k] == hi) return crossV[k];
    const int i = cls[a] < 0 ? a : b, o = cls[a] < 0 ? b : a;  // inside end, outside end
    const double t = d[i] / (d[i] - d[o]);                     // d[i] < 0 < d[o]
    const int x = addVertex(out, Vec3(in.v[i] + t * (in.v[o] - in.v[i])));
    if (nCross >= P::kMaxVertices) capacityExceeded(M);
    crossLo[nCross] = static_cast<std::int16_t>(lo);
    crossHi[nCross] = static_cast<std::int16_t>(hi);
    crossV[nCross] = static_cast<std::int16_t>(x);
    ++nCross;
    return x;
  };

  // Cap edges, oriented for the cap (from where a face comes back in to where it left).
  std::array<std::int16_t, P::kMaxVertices> capFrom, capTo;
  int nCap = 0;
  auto addCapEdge = [&](int from, int to) {
    if (from == to) return;  // a face touching the plane at one vertex
    if (nCap >= P::kMaxVertices) capacityExceeded(M);
    capFrom[nCap] = static_cast<std::int16_t>(from);
    capTo[nCap] = static_cast<std::int16_t>(to);
    ++nCap;
  };

  int nl = 0;
  out.start[0] = 0;
  for (int f = 0; f < in.nf; ++f) {
    const int s = in.start[f], k = in.start[f + 1] - s;
    const int begin = nl;
    int exitV = -1, firstEntry = -1;
    for (int j = 0; j < k; ++j) {
      const int a = in.loop[s + j], b = in.loop[s + (j + 1) % k];
      if (cls[a] <= 0) addLoopEntry(out, nl, map[a]);
      if (cls[a] <= 0 && cls[b] > 0) {  // leaves the half-space
        exitV = cls[a] == 0 ? map[a] : crossing(a, b);
        if (cls[a] < 0) addLoopEntry(out, nl, exitV);
      } else if (cls[a] > 0 && cls[b] <= 0) {  // comes back in
        const int entry = cls[b] == 0 ? map[b] : crossing(a, b);
        if (cls[b] < 0) addLoopEntry(out, nl, entry);
        if (exitV >= 0) {
          addCapEdge(entry, exitV);
          exitV = -1;
        } else {
          firstEntry = entry;
        }
      }
    }
    if (exitV >= 0 && firstEntry >= 0) addCapEdge(firstEntry, exitV);
    if (nl - begin >= 3) {
      if (out.nf >= M) capacityExceeded(M);
      out.owner[out.nf] = in.owner[f];
      out.start[++out.nf] = static_cast<std::int16_t>(nl);
    } else {
      nl = begin;  // nothing (or only an edge or a vertex) of this face is left
    }
  }

  // The cap: chain its edges into one loop.
  if (nCap >= 3) {
    if (out.nf >= M) capacityExceeded(M);
    const int begin = nl;
    std::array<bool, P::kMaxVertices> used{};
    bool ok = true;
    int cur = capTo[0];
    used[0] = true;
    addLoopEntry(out, nl, capFrom[0]);
    for (int steps = 1; steps < nCap && ok; ++steps) {
      int next = -1;
      for (int e = 0; e < nCap; ++e)
        if (!used[e] && capFrom[e] == cur) {
          next = e;
          break;
        }
      if (next < 0) {
        ok = false;
        break;
      }
      used[next] = true;
      addLoopEntry(out, nl, cur);
      cur = capTo[next];
    }
    ok = ok && cur == capFrom[0];
    if (!ok) {
      // Degenerate: order the distinct cap corners by angle about their mean.
      nl = begin;
      std::array<std::int16_t, P::kMaxVertices> ids;
      int m = 0;
      for (int e = 0; e < nCap; ++e)
        for (int x : {capFrom[e], capTo[e]}) {
          bool seen = false;
          for (int q = 0; q < m && !seen; ++q) seen = ids[q] == x;
          if (!seen) ids[m++] = static_cast<std::int16_t>(x);
        }
      Vec3 mean = Vec3::Zero();
      for (int q = 0; q < m; ++q) mean += out.v[ids[q]];
      mean /= static_cast<double>(m);
      const Vec3 ax = n.unitOrthogonal(), ay = n.cross(ax);
      std::array<double, P::kMaxVertices> ang;
      for (int q = 0; q < m; ++q) {
        const Vec3 r = out.v[ids[q]] - mean;
        ang[q] = std::atan2(r.dot(ay), r.dot(ax));
      }
      for (int q = 1; q < m; ++q)  // insertion sort by angle, counter-clockwise about n
        for (int z = q; z > 0 && ang[z] < ang[z - 1]; --z) {
          std::swap(ang[z], ang[z - 1]);
          std::swap(ids[z], ids[z - 1]);
        }
      for (int q = 0; q < m; ++q) addLoopEntry(out, nl, ids[q]);
    }
    if (nl - begin >= 3) {
      out.owner[out.nf] = capOwner;
      out.start[++out.nf] = static_cast<std::int16_t>(nl);
    } else {
      nl = begin;
    }
  }
  return out.nf >= 4 ? Clip::kClipped : Clip::kEmpty;
}

// Clips by a sequence of planes, swapping between two buffers. start() is filled first.
template <int M>
class Clipper {
 public:
  Polyhedron<M>& start() { return a_; }
  // Clips the live polyhedron; false once it is empty.
  bool apply(const Vec3& n, double c, std::uint8_t capOwner = kSecond) {
    if (!cur_) return false;
    switch (clip(*cur_, n, c, capOwner, *spare_)) {
      case Clip::kUnchanged:
        return true;
      case Clip::kClipped:
        std::swap(cur_, spare_);
        return true;
      case Clip::kEmpty:
        cur_ = nullptr;
        return false;
    }
    return false;
  }
  const Polyhedron<M>& result() const { return *cur_; }

 private:
  Polyhedron<M> a_, b_;
  Polyhedron<M>* cur_ = &a_;
  Polyhedron<M>* spare_ = &b_;
};

// The tet as a polyhedron relative to `origin` (corners as columns, shifted), positively
// oriented; false if degenerate.
template <int M>
bool tetPolyhedron(const Mat34& x, const Vec3& origin, Polyhedron<M>& p) {
  std::array<Vec3, 4> c;
  for (int k = 0; k < 4; ++k) c[k] = x.col(k) - origin;
  const double det = (c[1] - c[0]).dot((c[2] - c[0]).cross(c[3] - c[0]));
  if (!(std::abs(det) > 0.0)) return false;
  const bool swapped = det < 0.0;
  if (swapped) std::swap(c[2], c[3]);
  p.nv = 4;
  for (int k = 0; k < 4; ++k) p.v[k] = c[k];
  static constexpr std::int16_t kFaces[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  p.nf = 4;
  for (int f = 0; f < 4; ++f) {
    p.start[f] = static_cast<std::int16_t>(3 * f);
    for (int j = 0; j < 3; ++j) p.loop[3 * f + j] = kFaces[f][j];
    // Face f is opposite (swapped) corner f: corners 2 and 3 trade places if swapped.
    p.owner[f] = static_cast<std::uint8_t>(swapped && f >= 2 ? 5 - f : f);
  }
  p.start[4] = 12;
  return true;
}

// Volume, centroid (plus `origin`) and the area vectors of the first cell's faces; with
// `faces`, also the area vector of every source face (owner indices 0 .. 7).
template <int M>
Overlap integrate(const Polyhedron<M>& p, const Vec3& origin, TetPairFaceAreas* faces = nullptr) {
  Overlap o;
  const Vec3 ref = p.v[p.loop[0]];
  double vol6 = 0.0;
  Vec3 moment = Vec3::Zero();
  Vec3 grad = Vec3::Zero();
  for (int f = 0; f < p.nf; ++f) {
    const int s = p.start[f], e = p.start[f + 1];
    const Vec3 a = p.v[p.loop[s]] - ref;
    Vec3 area = Vec3::Zero();
    for (int i = s + 1; i + 1 < e; ++i) {
      const Vec3 b = p.v[p.loop[i]] - ref, c = p.v[p.loop[i + 1]] - ref;
      const double v6 = a.dot(b.cross(c));
      vol6 += v6;
      moment += v6 * (a + b + c);
      area += (b - a).cross(c - a);
    }
    if (p.owner[f] < kSecond) grad += 0.5 * area;
    if (faces != nullptr) {
      if (p.owner[f] < kSecond)
        faces->first[p.owner[f]] += 0.5 * area;
      else if (p.owner[f] < kSecond + 4)
        faces->second[p.owner[f] - kSecond] += 0.5 * area;
    }
  }
  if (!(vol6 > 0.0)) return o;
  o.volume = vol6 / 6.0;
  o.centroid = ref + moment / (4.0 * vol6) + origin;
  o.gradient = grad;
  return o;
}

// Outward unit normals and offsets of a tet's faces (relative to `origin`); false if degenerate.
bool tetPlanes(const Mat34& x, const Vec3& origin, std::array<Vec3, 4>& n,
               std::array<double, 4>& c) {
  std::array<Vec3, 4> y;
  for (int k = 0; k < 4; ++k) y[k] = x.col(k) - origin;
  const double det = (y[1] - y[0]).dot((y[2] - y[0]).cross(y[3] - y[0]));
  if (!(std::abs(det) > 0.0)) return false;
  const bool swapped = det < 0.0;
  if (swapped) std::swap(y[2], y[3]);
  static constexpr int kFaces[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  for (int g = 0; g < 4; ++g) {
    // Plane f is the face opposite corner f of the caller's numbering.
    const int f = swapped && g >= 2 ? 5 - g : g;
    const Vec3& a = y[kFaces[g][0]];
    const Vec3& b = y[kFaces[g][1]];
    const Vec3& q = y[kFaces[g][2]];
    const Vec3 cr = (b - a).cross(q - a);
    const double len = cr.norm();
    if (!(len > 0.0)) return false;
    n[f] = cr / len;
    c[f] = n[f].dot((a + b + q) / 3.0);
  }
  return true;
}

constexpr int kSmall = 16;  // tet, tet-tet (8 faces at most), tet-box (10), tet-halfspace (5)

}  // namespace

Overlap tetTetOverlap(const Mat34& first, const Mat34& second) {
  return tetTetOverlap(first, second, nullptr);
}

Overlap tetTetOverlap(const Mat34& first, const Mat34& second, TetPairFaceAreas* faces) {
  if (faces != nullptr) *faces = TetPairFaceAreas{};
  // Disjoint bounding boxes: nothing to clip.
  const Vec3 lo1 = first.rowwise().minCoeff(), hi1 = first.rowwise().maxCoeff();
  const Vec3 lo2 = second.rowwise().minCoeff(), hi2 = second.rowwise().maxCoeff();
  if ((lo1.array() > hi2.array()).any() || (lo2.array() > hi1.array()).any()) return {};
  const Vec3 origin = first.col(0);
  std::array<Vec3, 4> n;
  std::array<double, 4> c;
  Clipper<kSmall> clipper;
  if (!tetPolyhedron(first, origin, clipper.start()) || !tetPlanes(second, origin, n, c)) return {};
  for (int f = 0; f < 4; ++f)
    if (!clipper.apply(n[f], c[f], static_cast<std::uint8_t>(kSecond + f))) return {};
  const Overlap o = integrate(clipper.result(), origin, faces);
  if (faces != nullptr && !(o.volume > 0.0)) *faces = TetPairFaceAreas{};
  return o;
}

Overlap tetHalfspaceOverlap(const Mat34& tet, const Vec3& normal, double offset) {
  const Vec3 origin = tet.col(0);
  Clipper<kSmall> clipper;
  if (!tetPolyhedron(tet, origin, clipper.start())) return {};
  const double len = normal.norm();
  const Vec3 n = normal / len;
  if (!clipper.apply(n, offset / len - n.dot(origin))) return {};
  return integrate(clipper.result(), origin);
}

Overlap tetBoxOverlap(const Mat34& tet, const Vec3& halfExtents) {
  const Vec3 lo = tet.rowwise().minCoeff(), hi = tet.rowwise().maxCoeff();
  if ((lo.array() > halfExtents.array()).any() || (hi.array() < -halfExtents.array()).any())
    return {};
  const Vec3 origin = tet.col(0);
  Clipper<kSmall> clipper;
  if (!tetPolyhedron(tet, origin, clipper.start())) return {};
  for (int a = 0; a < 3; ++a)
    for (double s : {1.0, -1.0}) {
      Vec3 n = Vec3::Zero();
      n[a] = s;
      if (!clipper.apply(n, halfExtents[a] - s * origin[a])) return {};
    }
  return integrate(clipper.result(), origin);
}

Overlap tetPolytopeOverlap(const Mat34& tet, const ConvexPolytope& polytope) {
  const Vec3 origin = tet.col(0);
  Clipper<kMaxPolytopeOverlapFaces> clipper;
  if (!tetPolyhedron(tet, origin, clipper.start())) return {};
  for (int f = 0; f < polytope.faceCount(); ++f) {
    const Vec3& n = polytope.normals[f];
    if (!clipper.apply(n, polytope.offsets[f] - n.dot(origin))) return {};
  }
  return integrate(clipper.result(), origin);
}

Eigen::Vector4d barycentricCoordinates(const Mat34& tet, const Vec3& point) {
  Mat3 e;
  for (int k = 0; k < 3; ++k) e.col(k) = tet.col(k + 1) - tet.col(0);
  const double det = e.determinant();
  double longest = 0.0;
  for (int i = 0; i < 4; ++i)
    for (int j = i + 1; j < 4; ++j) longest = std::max(longest, (tet.col(i) - tet.col(j)).norm());
  if (!(std::abs(det) > 1e-14 * longest * longest * longest))
    return Eigen::Vector4d::Constant(0.25);
  // Cramer's rule: lambda_k = det(e with column k replaced by r) / det.
  const Vec3 r = point - tet.col(0);
  Eigen::Vector4d w;
  w[1] = r.dot(e.col(1).cross(e.col(2))) / det;
  w[2] = e.col(0).dot(r.cross(e.col(2))) / det;
  w[3] = e.col(0).dot(e.col(1).cross(r)) / det;
  w[0] = 1.0 - w[1] - w[2] - w[3];
  return w;
}

Mat34 distributeForce(const Mat34& tet, const Vec3& point, const Vec3& force) {
  const Eigen::Vector4d w = barycentricCoordinates(tet, point);
  Mat34 f;
  for (int k = 0; k < 4; ++k) f.col(k) = w[k] * force;
  return f;
}

}  // namespace bf::geometry
