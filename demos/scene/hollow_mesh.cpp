#include "scene/hollow_mesh.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <utility>

#include <Eigen/Geometry>

#include "bullet_fracture/error.h"
#include "bullet_fracture/geometry/aabb_tree.h"
#include "bullet_fracture/geometry/signed_distance.h"
#include "bullet_fracture/hash.h"
#include "bullet_fracture/io/mesh_readers.h"
#include "scene/mesh_cache.h"

namespace bf::scene {

namespace fs = std::filesystem;

namespace {

// Changes whenever the meshing or hollowing below changes, so the cache never serves a mesh
// made by older code.
constexpr const char* kAlgorithm = "surface-mesh-v1";

std::string str(double v) {
  std::ostringstream s;
  s.imbue(std::locale::classic());
  s.precision(17);
  s << v;
  return s.str();
}

std::string shellQuote(const std::string& s) {
  std::string q = !s.empty() && s[0] == '-' ? "'./" : "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// Whitespace-separated tokens of an OFF file with their line numbers; `#` comments dropped.
struct Token {
  std::string text;
  int line;
};

std::vector<Token> tokens(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(path + ":0: cannot open file");
  std::vector<Token> out;
  int lineNo = 0;
  for (std::string line; std::getline(in, line);) {
    ++lineNo;
    const std::size_t hash = line.find('#');
    if (hash != std::string::npos) line.erase(hash);
    std::istringstream ls(line);
    for (std::string t; ls >> t;) out.push_back({t, lineNo});
  }
  return out;
}

class OffReader {
 public:
  explicit OffReader(std::string path) : path_(std::move(path)), tokens_(tokens(path_)) {}

  TriSurface read() {
    if (tokens_.empty() || tokens_[0].text != "OFF")
      fail(tokens_.empty() ? 1 : tokens_[0].line, "not an ASCII OFF file (expected 'OFF' first)");
    next_ = 1;
    const long long nv = integer("vertex count", 0, 100000000);
    const long long nf = integer("face count", 0, 100000000);
    integer("edge count", 0, std::numeric_limits<int>::max());
    TriSurface s;
    s.vertices.resize(3, nv);
    for (long long v = 0; v < nv; ++v)
      for (int a = 0; a < 3; ++a) s.vertices(a, v) = real("vertex coordinate");
    for (long long f = 0; f < nf; ++f) {
      const int line = peekLine();
      const long long k = integer("face corner count", 3, 1000000);
      std::vector<std::int32_t> c(static_cast<std::size_t>(k));
      for (auto& i : c) i = static_cast<std::int32_t>(integer("face vertex index", 0, nv - 1));
      for (std::size_t i = 1; i + 1 < c.size(); ++i) s.triangles.push_back({c[0], c[i], c[i + 1]});
      // Colour values after the indices (allowed by OFF) end at the line's end.
      while (next_ < tokens_.size() && tokens_[next_].line == line) ++next_;
    }
    return s;
  }

 private:
  [[noreturn]] void fail(int line, const std::string& what) const {
    throw Error(path_ + ":" + std::to_string(line) + ": " + what);
  }
  int peekLine() const { return next_ < tokens_.size() ? tokens_[next_].line : tokens_.back().line; }
  const Token& take(const std::string& what) {
    if (next_ >= tokens_.size()) fail(tokens_.back().line, "file ends before the " + what);
    return tokens_[next_++];
  }
  long long integer(const std::string& what, long long lo, long long hi) {
    const Token& t = take(what);
    char* end = nullptr;
    const long long v = std::strtoll(t.text.c_str(), &end, 10);
    if (end == t.text.c_str() || *end != '\0') fail(t.line, what + " is not an integer: " + t.text);
    if (v < lo || v > hi)
      fail(t.line, what + " " + t.text + " out of range [" + std::to_string(lo) + ", " +
                       std::to_string(hi) + "]");
    return v;
  }
  double real(const std::string& what) {
    const Token& t = take(what);
    std::istringstream s(t.text);
    s.imbue(std::locale::classic());
    double v = 0.0;
    s >> v;
    if (s.fail() || !s.eof() || !std::isfinite(v))
      fail(t.line, what + " is not a finite number: " + t.text);
    return v;
  }

  std::string path_;
  std::vector<Token> tokens_;
  std::size_t next_ = 0;
};

// Disjoint sets with path halving; the root of a set is its smallest member, so roots, and
// anything derived from them, depend only on the connectivity.
struct DisjointSets {
  std::vector<int> parent;
  explicit DisjointSets(int n) : parent(static_cast<std::size_t>(n)) {
    for (int i = 0; i < n; ++i) parent[static_cast<std::size_t>(i)] = i;
  }
  int find(int i) {
    while (parent[static_cast<std::size_t>(i)] != i) {
      int& p = parent[static_cast<std::size_t>(i)];
      p = parent[static_cast<std::size_t>(p)];
      i = p;
    }
    return i;
  }
  void unite(int a, int b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (b < a) std::swap(a, b);
    parent[static_cast<std::size_t>(b)] = a;
  }
};

void writeSurfaceGmsh(const std::string& path, const TriSurface& s, double scale) {
  std::ofstream out(path);
  if (!out) throw Error(path + ":0: cannot write file");
  out.imbue(std::locale::classic());
  out.precision(17);
  out << "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n" << s.vertices.cols() << "\n";
  for (Eigen::Index v = 0; v < s.vertices.cols(); ++v)
    out << v + 1 << " " << scale * s.vertices(0, v) << " " << scale * s.vertices(1, v) << " "
        << scale * s.vertices(2, v) << "\n";
  out << "$EndNodes\n$Elements\n" << s.triangles.size() << "\n";
  for (std::size_t t = 0; t < s.triangles.size(); ++t) {
    const Tri& c = s.triangles[t];
    out << t + 1 << " 2 2 1 1 " << c[0] + 1 << " " << c[1] + 1 << " " << c[2] + 1 << "\n";
  }
  out << "$EndElements\n";
  if (!out) throw Error(path + ":0: write failed");
}

}  // namespace

TriSurface readOff(const std::string& path) { return OffReader(path).read(); }

void checkClosedSurface(const TriSurface& s, const std::string& source) {
  if (s.triangles.size() < 4)
    throw Error(source + ":0: a closed surface needs at least 4 triangles (got " +
                std::to_string(s.triangles.size()) + ")");
  // Directed edge -> how many triangles use it in that direction.
  std::map<std::pair<std::int32_t, std::int32_t>, int> directed;
  for (std::size_t t = 0; t < s.triangles.size(); ++t) {
    const Tri& c = s.triangles[t];
    if (c[0] == c[1] || c[1] == c[2] || c[2] == c[0])
      throw Error(source + ":0: triangle " + std::to_string(t + 1) + " repeats a corner");
    for (int e = 0; e < 3; ++e) ++directed[{c[e], c[(e + 1) % 3]}];
  }
  auto edge = [](std::int32_t a, std::int32_t b) {
    return "edge " + std::to_string(a + 1) + "-" + std::to_string(b + 1);
  };
  for (const auto& [e, n] : directed) {
    if (n > 1)
      throw Error(source + ":0: not a closed consistently oriented surface: " +
                  edge(e.first, e.second) + " is used " + std::to_string(n) +
                  " times in the same direction (non-manifold or inconsistently wound)");
    if (directed.find({e.second, e.first}) == directed.end())
      throw Error(source + ":0: not a closed surface: " + edge(e.first, e.second) +
                  " belongs to one triangle only (a hole)");
  }
}

double surfaceArea(const TriSurface& s) {
  double a = 0.0;
  for (const Tri& c : s.triangles) {
    const Vec3 p = s.vertices.col(c[0]), q = s.vertices.col(c[1]), r = s.vertices.col(c[2]);
    a += 0.5 * (q - p).cross(r - p).norm();
  }
  return a;
}

double enclosedVolume(const TriSurface& s) {
  double v = 0.0;
  for (const Tri& c : s.triangles) {
    const Vec3 p = s.vertices.col(c[0]), q = s.vertices.col(c[1]), r = s.vertices.col(c[2]);
    v += p.dot(q.cross(r)) / 6.0;
  }
  return v;
}

TetMesh hollowMesh(const TetMesh& solid, double thickness, const std::string& source) {
  if (!std::isfinite(thickness) || !(thickness > 0.0))
    throw Error(source + ":0: wall thickness must be a finite length > 0, metres (got " +
                str(thickness) + ")");
  const int nTets = solid.tetCount();
  if (nTets == 0) throw Error(source + ":0: no tetrahedra to hollow");
  const std::vector<Tri> faces = boundaryFaces(solid.tets);
  std::vector<geometry::Aabb> boxes;
  boxes.reserve(faces.size());
  for (const Tri& f : faces) {
    geometry::Aabb b = geometry::Aabb::empty();
    for (int k = 0; k < 3; ++k) b.expand(solid.nodes.col(f[static_cast<std::size_t>(k)]));
    boxes.push_back(b);
  }
  geometry::AabbTree tree;
  tree.build(boxes);

  // Tets whose centroid is within the wall.
  std::vector<char> keep(static_cast<std::size_t>(nTets), 0);
  for (int t = 0; t < nTets; ++t) {
    const Tet& c = solid.tets[static_cast<std::size_t>(t)];
    const Vec3 centroid = 0.25 * (solid.nodes.col(c[0]) + solid.nodes.col(c[1]) +
                                  solid.nodes.col(c[2]) + solid.nodes.col(c[3]));
    double nearest = std::numeric_limits<double>::infinity();
    geometry::Aabb probe = geometry::Aabb::empty();
    probe.expand(centroid);
    tree.query(probe.inflated(thickness), [&](std::int32_t leaf) {
      const Tri& f = faces[static_cast<std::size_t>(leaf)];
      const double d = std::abs(geometry::triangleDistance(centroid, solid.nodes.col(f[0]),
                                                           solid.nodes.col(f[1]),
                                                           solid.nodes.col(f[2]))
                                    .distance);
      nearest = std::min(nearest, d);
    });
    keep[static_cast<std::size_t>(t)] = nearest < thickness ? 1 : 0;
  }

  // Face-connected groups of kept tets; keep the largest (ties: lowest root = lowest tet).
  DisjointSets sets(nTets);
  std::map<std::array<std::int32_t, 3>, int> faceOwner;
  for (int t = 0; t < nTets; ++t) {
    if (!keep[static_cast<std::size_t>(t)]) continue;
    const Tet& c = solid.tets[static_cast<std::size_t>(t)];
    for (int skip = 0; skip < 4; ++skip) {
      std::array<std::int32_t, 3> f{};
      int n = 0;
      for (int k = 0; k < 4; ++k)
        if (k != skip) f[static_cast<std::size_t>(n++)] = c[static_cast<std::size_t>(k)];
      std::sort(f.begin(), f.end());
      const auto [it, inserted] = faceOwner.emplace(f, t);
      if (!inserted) sets.unite(it->second, t);
    }
  }
  std::vector<int> groupSize(static_cast<std::size_t>(nTets), 0);
  int best = -1;
  for (int t = 0; t < nTets; ++t) {
    if (!keep[static_cast<std::size_t>(t)]) continue;
    const int r = sets.find(t);
    ++groupSize[static_cast<std::size_t>(r)];
  }
  for (int r = 0; r < nTets; ++r)
    if (groupSize[static_cast<std::size_t>(r)] > 0 &&
        (best < 0 || groupSize[static_cast<std::size_t>(r)] > groupSize[static_cast<std::size_t>(best)]))
      best = r;
  if (best < 0)
    throw Error(source + ":0: no tetrahedron has its centroid within the wall thickness " +
                str(thickness) + " m of the surface (make the wall thicker or the elements smaller)");

  TetMesh shell;
  std::vector<std::int32_t> newIndex(static_cast<std::size_t>(solid.nodeCount()), -1);
  for (int t = 0; t < nTets; ++t)
    if (keep[static_cast<std::size_t>(t)] && sets.find(t) == best)
      for (std::int32_t n : solid.tets[static_cast<std::size_t>(t)]) newIndex[static_cast<std::size_t>(n)] = 0;
  int nNodes = 0;
  for (auto& i : newIndex)
    if (i == 0) i = nNodes++;
  shell.nodes.resize(3, nNodes);
  for (int n = 0; n < solid.nodeCount(); ++n)
    if (newIndex[static_cast<std::size_t>(n)] >= 0)
      shell.nodes.col(newIndex[static_cast<std::size_t>(n)]) = solid.nodes.col(n);
  const bool tagged = solid.physicalTag.size() == solid.tets.size();
  for (int t = 0; t < nTets; ++t) {
    if (!keep[static_cast<std::size_t>(t)] || sets.find(t) != best) continue;
    Tet c = solid.tets[static_cast<std::size_t>(t)];
    for (auto& n : c) n = newIndex[static_cast<std::size_t>(n)];
    shell.tets.push_back(c);
    if (tagged) shell.physicalTag.push_back(solid.physicalTag[static_cast<std::size_t>(t)]);
  }
  return shell;
}

std::string cgalDataArchive() { return "/usr/share/doc/libcgal-dev/data.tar.gz"; }

bool isCgalSurfaceName(const std::string& name) {
  const std::string prefix = kCgalPrefix;
  if (name.rfind(prefix, 0) != 0) return false;
  const std::string rel = name.substr(prefix.size());
  if (rel.size() <= 4 || rel.compare(rel.size() - 4, 4, ".off") != 0) return false;
  if (rel.front() == '/' || rel.find("..") != std::string::npos) return false;
  for (char c : rel)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.' || c == '/'))
      return false;
  return true;
}

std::string surfaceFile(const std::string& name, const std::string& cacheDir) {
  if (name.rfind(kCgalPrefix, 0) != 0) return name;
  if (!isCgalSurfaceName(name))
    throw Error(name + ":0: not a CGAL data name (cgal:<path>.off inside " + cgalDataArchive() + ")");
  const std::string rel = name.substr(std::string(kCgalPrefix).size());
  const fs::path dest = fs::path(cacheDir) / "cgal" / rel;
  std::error_code ec;
  if (fs::is_regular_file(dest, ec)) return dest.string();
  const std::string archive = cgalDataArchive();
  if (!fs::is_regular_file(archive, ec))
    throw Error(name + ":0: CGAL's example data " + archive +
                " is missing: install Debian's libcgal-demo package (apt-get install "
                "libcgal-demo, or scripts/install-deps.sh)");
  fs::create_directories(dest.parent_path(), ec);
  if (ec) throw Error(dest.parent_path().string() + ":0: cannot create directory: " + ec.message());
  const std::string tmp = dest.string() + ".part-" + std::to_string(getpid());
  const std::string log = tmp + ".log";
  const std::string cmd = "tar -xzOf " + shellQuote(archive) + " " + shellQuote("data/" + rel) +
                          " > " + shellQuote(tmp) + " 2> " + shellQuote(log) + " < /dev/null";
  const int status = std::system(cmd.c_str());
  if (status != 0) {
    std::ifstream l(log);
    std::string first;
    std::getline(l, first);
    fs::remove(tmp, ec);
    fs::remove(log, ec);
    throw Error(name + ":0: cannot extract data/" + rel + " from " + archive +
                (first.empty() ? std::string() : " (" + first + ")"));
  }
  fs::remove(log, ec);
  fs::rename(tmp, dest, ec);  // atomic; a parallel extraction writes the same bytes
  if (ec) throw Error(dest.string() + ":0: cannot move the extracted surface into place: " + ec.message());
  return dest.string();
}

TetMesh cachedSurfaceMesh(const std::string& surfacePath, double size, double thickness,
                          double scale, const std::string& cacheDir, bool* made) {
  if (!std::isfinite(size) || !(size > 0.0))
    throw Error(surfacePath + ":0: element size must be a finite length > 0, metres (got " +
                str(size) + ")");
  if (!std::isfinite(thickness) || !(thickness >= 0.0))
    throw Error(surfacePath + ":0: wall thickness must be a finite length >= 0, metres (got " +
                str(thickness) + ")");
  if (!std::isfinite(scale) || !(scale > 0.0))
    throw Error(surfacePath + ":0: scale must be a finite number > 0 (got " + str(scale) + ")");
  const std::string file = surfaceFile(surfacePath, cacheDir);
  std::uint64_t key = kFnv1aBasis;
  key = hashFile(file, key);
  key = hashText(std::string(kAlgorithm) + ";scale=" + str(scale) + ";size=" + str(size) +
                     ";thickness=" + str(thickness) + ";" + gmshVersion(),
                 key);
  const std::string stem = fs::path(file).stem().string() + (thickness > 0.0 ? "-hollow" : "-solid");
  return cachedMesh(cacheDir, stem, key, [&](const std::string& work) {
    TriSurface surface = readOff(file);
    checkClosedSurface(surface, file);
    const std::string surfaceMsh = (fs::path(work) / "surface.msh").string();
    writeSurfaceGmsh(surfaceMsh, surface, scale);
    const std::string geo = (fs::path(work) / "solid.geo").string();
    {
      std::ofstream g(geo);
      // The surface is remeshed at the element size: split into patches that can be
      // parametrised, then rebuilt as geometry and closed into one volume.
      g << "Merge \"surface.msh\";\n"
           "ClassifySurfaces{40 * Pi / 180, 1, 1, Pi};\n"
           "CreateGeometry;\n"
           "Surface Loop(1) = Surface{:};\n"
           "Volume(1) = {1};\n";
      if (!g) throw Error(geo + ":0: cannot write file");
    }
    TetMesh mesh = io::meshGeoWithGmsh(geo, size, work);
    if (thickness > 0.0) mesh = hollowMesh(mesh, thickness, file);
    const std::string out = (fs::path(work) / (stem + ".msh")).string();
    writeGmsh22(out, mesh);
    return out;
  }, made);
}

void writeGmsh22(const std::string& path, const TetMesh& mesh) {
  std::ofstream out(path);
  if (!out) throw Error(path + ":0: cannot write file");
  out.imbue(std::locale::classic());
  out.precision(17);
  out << "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n" << mesh.nodeCount() << "\n";
  for (int n = 0; n < mesh.nodeCount(); ++n)
    out << n + 1 << " " << mesh.nodes(0, n) << " " << mesh.nodes(1, n) << " " << mesh.nodes(2, n)
        << "\n";
  out << "$EndNodes\n$Elements\n" << mesh.tetCount() << "\n";
  const bool tagged = mesh.physicalTag.size() == mesh.tets.size();
  for (int t = 0; t < mesh.tetCount(); ++t) {
    const Tet& c = mesh.tets[static_cast<std::size_t>(t)];
    out << t + 1 << " 4 2 " << (tagged ? mesh.physicalTag[static_cast<std::size_t>(t)] : 0) << " 1 "
        << c[0] + 1 << " " << c[1] + 1 << " " << c[2] + 1 << " " << c[3] + 1 << "\n";
  }
  out << "$EndElements\n";
  if (!out) throw Error(path + ":0: write failed");
}

}  // namespace bf::scene
