#include "bullet_fracture/io/mesh_readers.h"

#include <sys/wait.h>

#include <algorithm>
#include <cctype>
#include <climits>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <locale>
#include <sstream>
#include <unordered_map>
#include <utility>

#include "bullet_fracture/error.h"
#include "io/line_reader.h"

namespace bf::io {
namespace {

namespace fs = std::filesystem;
using detail::LineReader;

// Counts are kept below INT32_MAX because Tet indices are int32.
constexpr std::int64_t kMaxCount = INT32_MAX - 1;

std::string str(std::int64_t v) { return std::to_string(v); }

// Nodes per element for Gmsh element types (GmshDefines.h); 0 = unknown or variable-size.
// Types 32 and 33 changed meaning between Gmsh versions, so they are treated as unknown.
int gmshNodesPerElement(std::int64_t type) {
  // clang-format off
  static constexpr int kNodes[] = {
        0,   2,  3,  4,  4,  8,  6,  5,  3,  6,  //  0- 9
        9,  10, 27, 18, 14,  1,  8, 20, 15, 13,  // 10-19
        9,  10, 12, 15, 15, 21,  4,  5,  6, 20,  // 20-29
       35,  56,  0,  0,  0,  0, 16, 25, 36, 12,  // 30-39
       16,  20, 28, 36, 45, 55, 66, 49, 64, 81,  // 40-49
      100, 121, 18, 21, 24, 27, 30, 24, 28, 32,  // 50-59
       36,  40,  7,  8,  9, 10, 11};             // 60-66
  // clang-format on
  constexpr std::int64_t n = sizeof(kNodes) / sizeof(kNodes[0]);
  return type > 0 && type < n ? kNodes[type] : 0;
}
constexpr std::int64_t kGmshTet4 = 4;

// Maps file node tags to 0-based columns: a dense table when tags are compact (the usual
// case, and the fastest), a sorted table otherwise.
class NodeIndex {
 public:
  void build(const std::vector<std::int64_t>& tags, const std::vector<long>& lines,
             const LineReader& in) {
    if (tags.empty()) return;
    const auto [lo, hi] = std::minmax_element(tags.begin(), tags.end());
    min_ = *lo;
    const std::uint64_t span = static_cast<std::uint64_t>(*hi) - static_cast<std::uint64_t>(*lo);
    if (span < 4 * tags.size() + 1024) {
      dense_.assign(span + 1, -1);
      for (std::size_t i = 0; i < tags.size(); ++i) {
        std::int32_t& slot = dense_[static_cast<std::size_t>(tags[i] - min_)];
        if (slot >= 0) repeated(in, tags[i], lines[static_cast<std::size_t>(slot)], lines[i]);
        slot = static_cast<std::int32_t>(i);
      }
    } else {
      sorted_.reserve(tags.size());
      for (std::size_t i = 0; i < tags.size(); ++i)
        sorted_.emplace_back(tags[i], static_cast<std::int32_t>(i));
      std::sort(sorted_.begin(), sorted_.end());
      for (std::size_t i = 1; i < sorted_.size(); ++i)
        if (sorted_[i].first == sorted_[i - 1].first)
          repeated(in, sorted_[i].first, lines[static_cast<std::size_t>(sorted_[i - 1].second)],
                   lines[static_cast<std::size_t>(sorted_[i].second)]);
    }
  }

  // Column of `tag`, or -1.
  std::int32_t find(std::int64_t tag) const {
    if (!dense_.empty()) {
      if (tag < min_ || tag - min_ >= static_cast<std::int64_t>(dense_.size())) return -1;
      return dense_[static_cast<std::size_t>(tag - min_)];
    }
    const auto it = std::lower_bound(sorted_.begin(), sorted_.end(),
                                     std::make_pair(tag, std::int32_t{INT32_MIN}));
    return it != sorted_.end() && it->first == tag ? it->second : -1;
  }

 private:
  [[noreturn]] static void repeated(const LineReader& in, std::int64_t tag, long first,
                                    long again) {
    in.failAt(std::max(first, again), "node tag " + str(tag) + " appears twice (also on line " +
                                          str(std::min(first, again)) + ")");
  }

  std::int64_t min_ = 0;
  std::vector<std::int32_t> dense_;
  std::vector<std::pair<std::int64_t, std::int32_t>> sorted_;
};

// Gmsh MSH 2.2 / 4.1 ASCII reader; one object per file.
class GmshReader {
 public:
  explicit GmshReader(const std::string& path) : in_(path, 0) {}

  TetMesh read() {
    while (in_.next()) {
      if (!in_.isMarker())
        in_.fail("expected a section marker such as $Nodes, found '" +
                 std::string(in_.tokens()[0]) + "'");
      const std::string name(in_.tokens()[0]);
      if (name.rfind("$End", 0) == 0) in_.fail(name + " without a matching section start");
      if (version_ == 0 && name != "$MeshFormat")
        in_.fail("expected $MeshFormat as the first section, found " + name);
      if (name == "$MeshFormat") {
        format();
      } else if (name == "$Entities" && version_ == 4) {
        entities();
      } else if (name == "$Nodes") {
        if (haveNodes_) in_.fail("second $Nodes section");
        version_ == 2 ? nodes2() : nodes4();
        haveNodes_ = true;
        index_.build(nodeTags_, nodeLines_, in_);
        std::vector<long>().swap(nodeLines_);
        std::vector<std::int64_t>().swap(nodeTags_);
      } else if (name == "$Elements") {
        if (!haveNodes_) in_.fail("$Elements before $Nodes");
        if (haveElements_) in_.fail("second $Elements section");
        version_ == 2 ? elements2() : elements4();
        haveElements_ = true;
      } else {
        skip(name);  // $PhysicalNames, $Periodic, $NodeData, ...: not needed for the mesh
      }
    }
    if (version_ == 0) in_.fail("no $MeshFormat section (not a Gmsh MSH file?)");
    if (!haveNodes_) in_.fail("file ended without a $Nodes section");
    if (!haveElements_) in_.fail("file ended without an $Elements section");
    mesh_.nodes =
        Eigen::Map<const Points>(xyz_.data(), 3, static_cast<Eigen::Index>(xyz_.size() / 3));
    return std::move(mesh_);
  }

 private:
  void format() {
    if (version_ != 0) in_.fail("second $MeshFormat section");
    header("$MeshFormat");
    in_.expectCount(3, "version file-type data-size");
    const double v = in_.real(0, "MSH version");
    if (v >= 2.0 && v < 3.0)
      version_ = 2;
    else if (std::abs(v - 4.1) < 1e-9)
      version_ = 4;
    else
      in_.fail("unsupported MSH version " + std::string(in_.tokens()[0]) +
               " (MSH 2.2 and 4.1 are read)");
    const int fileType = in_.integerIn(1, 0, 1, "file-type");
    if (fileType == 1) in_.fail("binary MSH files are not supported; save the mesh as ASCII");
    in_.integer(2, "data-size");
    end("$EndMeshFormat", "format lines", 1, 1, in_.lineNo());
  }

  // 4.1: only the physical tags of volumes are needed, to label the tets.
  void entities() {
    header("$Entities");
    const long h = in_.lineNo();
    in_.expectCount(4, "numPoints numCurves numSurfaces numVolumes");
    std::int64_t counts[4];
    for (int k = 0; k < 4; ++k) counts[k] = in_.integerIn(k, 0, kMaxCount, "entity count");
    const std::int64_t total = counts[0] + counts[1] + counts[2] + counts[3];
    for (std::int64_t i = 0; i < total; ++i) {
      entry("$EndEntities", "entities", total, i, h);
      if (i < counts[0] + counts[1] + counts[2]) continue;
      if (in_.size() < 8)
        in_.expectCount(8, "volumeTag minX minY minZ maxX maxY maxZ numPhysicalTags ...");
      const std::int64_t tag = in_.integer(0, "volume tag");
      const int nPhys =
          in_.integerIn(7, 0, static_cast<std::int64_t>(in_.size()) - 8, "numPhysicalTags");
      if (nPhys > 0) volumePhysical_[tag] = in_.integerIn(8, INT_MIN, INT_MAX, "physical tag");
    }
    end("$EndEntities", "entities", total, total, h);
  }

  void nodes2() {
    header("$Nodes");
    const long h = in_.lineNo();
    in_.expectCount(1, "number of nodes");
    const std::int64_t n = in_.integerIn(0, 0, kMaxCount, "node count");
    reserveNodes(n);
    for (std::int64_t i = 0; i < n; ++i) {
      entry("$EndNodes", "nodes", n, i, h);
      in_.expectCount(4, "node-tag x y z");
      addNodeTag(in_.integer(0, "node tag"));
      addCoordinates();
    }
    end("$EndNodes", "nodes", n, n, h);
  }

  void nodes4() {
    header("$Nodes");
    const long h = in_.lineNo();
    in_.expectCount(4, "numEntityBlocks numNodes minNodeTag maxNodeTag");
    const std::int64_t blocks = in_.integerIn(0, 0, kMaxCount, "numEntityBlocks");
    const std::int64_t n = in_.integerIn(1, 0, kMaxCount, "numNodes");
    reserveNodes(n);
    std::int64_t done = 0;
    for (std::int64_t b = 0; b < blocks; ++b) {
      entry("$EndNodes", "entity blocks", blocks, b, h);
      in_.expectCount(4, "entityDim entityTag parametric numNodesInBlock");
      const int dim = in_.integerIn(0, 0, 3, "entityDim");
      const int parametric = in_.integerIn(2, 0, 1, "parametric");
      const std::int64_t m = blockSize("nodes", n, done, h);
      for (std::int64_t j = 0; j < m; ++j) {
        entry("$EndNodes", "nodes", n, done, h);
        in_.expectCount(1, "node tag");
        addNodeTag(in_.integer(0, "node tag"));
      }
      // Parametric nodes carry entityDim extra (u, v, w) coordinates, ignored here.
      const std::size_t perLine = 3 + static_cast<std::size_t>(parametric ? dim : 0);
      for (std::int64_t j = 0; j < m; ++j, ++done) {
        entry("$EndNodes", "nodes", n, done, h);
        in_.expectCount(perLine, parametric ? "x y z and parametric coordinates" : "x y z");
        addCoordinates(0);
      }
    }
    end("$EndNodes", "nodes", n, done, h);
  }

  void elements2() {
    header("$Elements");
    const long h = in_.lineNo();
    in_.expectCount(1, "number of elements");
    const std::int64_t n = in_.integerIn(0, 0, kMaxCount, "element count");
    for (std::int64_t i = 0; i < n; ++i) {
      entry("$EndElements", "elements", n, i, h);
      const char* layout = "elm-tag type num-tags tags... node-tags...";
      if (in_.size() < 3) in_.expectCount(3, layout);
      const std::int64_t elm = in_.integer(0, "element tag");
      const std::int64_t nodes = elementType(1);
      const int nTags = in_.integerIn(2, 0, 1000, "number of tags");
      in_.expectCount(3 + static_cast<std::size_t>(nTags + nodes), layout);
      if (in_.integer(1, "element type") != kGmshTet4) continue;
      const int phys = nTags > 0 ? in_.integerIn(3, INT_MIN, INT_MAX, "physical tag") : 0;
      addTet(elm, 3 + static_cast<std::size_t>(nTags), phys);
    }
    end("$EndElements", "elements", n, n, h);
  }

  void elements4() {
    header("$Elements");
    const long h = in_.lineNo();
    in_.expectCount(4, "numEntityBlocks numElements minElementTag maxElementTag");
    const std::int64_t blocks = in_.integerIn(0, 0, kMaxCount, "numEntityBlocks");
    const std::int64_t n = in_.integerIn(1, 0, kMaxCount, "numElements");
    std::int64_t done = 0;
    for (std::int64_t b = 0; b < blocks; ++b) {
      entry("$EndElements", "entity blocks", blocks, b, h);
      in_.expectCount(4, "entityDim entityTag elementType numElementsInBlock");
      const std::int64_t entity = in_.integer(1, "entityTag");
      const std::int64_t nodes = elementType(2);
      const bool tets = in_.integer(2, "elementType") == kGmshTet4;
      const std::int64_t m = blockSize("elements", n, done, h);
      const auto it = volumePhysical_.find(entity);
      const int phys = it == volumePhysical_.end() ? 0 : it->second;
      for (std::int64_t j = 0; j < m; ++j, ++done) {
        entry("$EndElements", "elements", n, done, h);
        in_.expectCount(1 + static_cast<std::size_t>(nodes), "element tag and node tags");
        if (tets) addTet(in_.integer(0, "element tag"), 1, phys);
      }
    }
    end("$EndElements", "elements", n, done, h);
  }

  // Node count of the element type in token k; an unknown type is an error.
  std::int64_t elementType(std::size_t k) {
    const std::int64_t type = in_.integer(k, "element type");
    const int nodes = gmshNodesPerElement(type);
    if (nodes == 0) in_.fail("unknown element type " + str(type));
    return nodes;
  }

  // numXInBlock (token 3) must fit in what the section header declared.
  std::int64_t blockSize(const char* what, std::int64_t n, std::int64_t done, long h) {
    const std::int64_t m = in_.integerIn(3, 0, kMaxCount, "block size");
    if (m > n - done)
      in_.fail("wrong count: block of " + str(m) + " " + what + " exceeds the " + str(n) +
               " declared on line " + str(h) + " (" + str(done) + " already read)");
    return m;
  }

  void addTet(std::int64_t elm, std::size_t first, int phys) {
    Tet t;
    for (int k = 0; k < 4; ++k) {
      const std::int64_t tag = in_.integer(first + static_cast<std::size_t>(k), "node tag");
      t[k] = index_.find(tag);
      if (t[k] < 0)
        in_.fail("element " + str(elm) + " refers to node tag " + str(tag) +
                 ", which is not in $Nodes");
    }
    mesh_.tets.push_back(t);
    mesh_.physicalTag.push_back(phys);
  }

  void reserveNodes(std::int64_t n) {
    // A corrupt header must not make us allocate gigabytes up front.
    const auto r = static_cast<std::size_t>(std::min<std::int64_t>(n, 1 << 20));
    xyz_.reserve(3 * r);
    nodeTags_.reserve(r);
    nodeLines_.reserve(r);
  }
  void addNodeTag(std::int64_t tag) {
    nodeTags_.push_back(tag);
    nodeLines_.push_back(in_.lineNo());
  }
  void addCoordinates(std::size_t first = 1) {
    static const char* const kAxis[3] = {"x coordinate", "y coordinate", "z coordinate"};
    for (std::size_t a = 0; a < 3; ++a) xyz_.push_back(in_.real(first + a, kAxis[a]));
  }

  // The line after a section marker; the file must not end there.
  void header(const char* section) {
    if (!in_.next()) in_.fail(std::string("truncated file: file ended inside ") + section);
    if (in_.isMarker())
      in_.fail(std::string("expected the ") + section + " header, found " +
               std::string(in_.tokens()[0]));
  }

  // The next data line of a section that has `done` of `declared` entries so far.
  void entry(const char* endMarker, const char* what, std::int64_t declared, std::int64_t done,
             long h) {
    if (!in_.next())
      in_.fail("truncated file: expected " + str(declared) + " " + what + ", file ended after " +
               str(done));
    if (in_.isMarker())
      in_.fail("wrong count: " + std::string(in_.tokens()[0]) + " after " + str(done) + " " + what +
               ", but line " + str(h) + " declares " + str(declared) +
               (in_.is(endMarker) ? "" : " (or a missing end marker)"));
  }

  // The end marker, after `done` of `declared` entries.
  void end(const char* endMarker, const char* what, std::int64_t declared, std::int64_t done,
           long h) {
    if (!in_.next()) in_.fail(std::string("truncated file: file ended before ") + endMarker);
    if (in_.is(endMarker) && done == declared) return;
    if (in_.is(endMarker))
      in_.fail("wrong count: " + std::string(endMarker) + " after " + str(done) + " " + what +
               ", but line " + str(h) + " declares " + str(declared));
    if (in_.isMarker())
      in_.fail("expected " + std::string(endMarker) + ", found " + std::string(in_.tokens()[0]));
    in_.fail("wrong count: more " + std::string(what) + " than the " + str(declared) +
             " declared on line " + str(h) + " (expected " + endMarker + ")");
  }

  void skip(const std::string& name) {
    const long start = in_.lineNo();
    const std::string endMarker = "$End" + name.substr(1);
    while (in_.next())
      if (in_.is(endMarker)) return;
    in_.fail("truncated file: " + name + " on line " + str(start) + " has no " + endMarker);
  }

  LineReader in_;
  int version_ = 0;  // 2 or 4 once $MeshFormat is read
  bool haveNodes_ = false, haveElements_ = false;
  std::vector<double> xyz_;
  std::vector<std::int64_t> nodeTags_;
  std::vector<long> nodeLines_;  // where each tag was read, for duplicate-tag messages
  NodeIndex index_;
  std::unordered_map<std::int64_t, int> volumePhysical_;  // 4.1 volume entity -> physical tag
  TetMesh mesh_;
};

// TetGen .node: returns the index of the first node (0 or 1), which numbers the .ele too.
std::int64_t readTetGenNodes(const std::string& path, Points& nodes) {
  LineReader in(path, '#');
  if (!in.next()) in.fail("empty file: expected the header 'N dim nattr nmarker'");
  const long h = in.lineNo();
  if (in.size() > 4) in.expectCount(4, "N dim nattr nmarker");
  const std::int64_t n = in.integerIn(0, 1, kMaxCount, "node count");
  if (in.size() > 1 && in.integer(1, "dimension") != 3)
    in.fail("dimension " + std::string(in.tokens()[1]) + " is not supported (only 3)");
  const int nAttr = in.size() > 2 ? in.integerIn(2, 0, 1000, "attribute count") : 0;
  const int nMarker = in.size() > 3 ? in.integerIn(3, 0, 1, "boundary marker count") : 0;
  const std::size_t perLine = 4 + static_cast<std::size_t>(nAttr + nMarker);
  std::vector<double> xyz;  // grown, not sized from a header that may be corrupt
  xyz.reserve(3 * static_cast<std::size_t>(std::min<std::int64_t>(n, 1 << 20)));
  std::int64_t first = 0;
  for (std::int64_t i = 0; i < n; ++i) {
    if (!in.next())
      in.fail("truncated file: expected " + str(n) + " nodes, file ended after " + str(i));
    in.expectCount(perLine, "index x y z, attributes, marker");
    const std::int64_t idx = in.integer(0, "node index");
    if (i == 0 && idx != 0 && idx != 1)
      in.fail("first node index must be 0 or 1, found " + str(idx));
    if (i == 0) first = idx;
    if (idx != first + i)
      in.fail("node index " + str(idx) + " out of sequence (expected " + str(first + i) + ")");
    xyz.push_back(in.real(1, "x coordinate"));
    xyz.push_back(in.real(2, "y coordinate"));
    xyz.push_back(in.real(3, "z coordinate"));
  }
  if (in.next())
    in.fail("wrong count: more nodes than the " + str(n) + " declared on line " + str(h));
  nodes = Eigen::Map<const Points>(xyz.data(), 3, static_cast<Eigen::Index>(n));
  return first;
}

void readTetGenElements(const std::string& path, const std::string& nodePath, std::int64_t first,
                        TetMesh& mesh) {
  LineReader in(path, '#');
  if (!in.next()) in.fail("empty file: expected the header 'M nodesPerTet nattr'");
  const long h = in.lineNo();
  if (in.size() > 3) in.expectCount(3, "M nodesPerTet nattr");
  const std::int64_t m = in.integerIn(0, 0, kMaxCount, "element count");
  const int perTet = in.size() > 1 ? in.integerIn(1, 4, 10, "nodes per tet") : 4;
  if (perTet != 4 && perTet != 10) in.fail("nodes per tet must be 4 or 10, found " + str(perTet));
  const int nAttr = in.size() > 2 ? in.integerIn(2, 0, 1000, "attribute count") : 0;
  const std::int64_t nNodes = mesh.nodeCount();
  mesh.tets.reserve(static_cast<std::size_t>(std::min<std::int64_t>(m, 1 << 22)));
  for (std::int64_t e = 0; e < m; ++e) {
    if (!in.next())
      in.fail("truncated file: expected " + str(m) + " elements, file ended after " + str(e));
    in.expectCount(1 + static_cast<std::size_t>(perTet + nAttr), "index, node indices, attributes");
    const std::int64_t idx = in.integer(0, "element index");
    Tet t;
    for (int k = 0; k < 4; ++k) {  // a 10-node tet's corners come first
      const std::int64_t v = in.integer(1 + static_cast<std::size_t>(k), "node index");
      if (v < first || v - first >= nNodes)
        in.fail("element " + str(idx) + " refers to node " + str(v) + ", which is not in " +
                nodePath + " (" + str(first) + ".." + str(first + nNodes - 1) + ")");
      t[k] = static_cast<std::int32_t>(v - first);
    }
    mesh.tets.push_back(t);
    if (nAttr > 0) {
      const double a = in.real(1 + static_cast<std::size_t>(perTet), "region attribute");
      if (!(std::abs(a) < 2.0e9))
        in.fail("region attribute " +
                std::string(in.tokens()[1 + static_cast<std::size_t>(perTet)]) +
                " is out of range");
      mesh.physicalTag.push_back(static_cast<int>(std::lround(a)));
    }
  }
  if (in.next())
    in.fail("wrong count: more elements than the " + str(m) + " declared on line " + str(h));
}

std::string lowerExtension(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext;
}

// POSIX shell single-quoting: safe for any path; "./" keeps a leading '-' from being an option.
std::string shellQuote(const std::string& s) {
  std::string q = !s.empty() && s[0] == '-' ? "'./" : "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// The first "Error" line gmsh logged (it names the .geo line at fault), as ": <line>", or "".
std::string firstGmshError(const std::string& log) {
  std::ifstream f(log);
  for (std::string l; std::getline(f, l);)
    if (l.rfind("Error", 0) == 0) return ": " + l;
  return "";
}

}  // namespace

TetMesh readGmsh(const std::string& path) { return GmshReader(path).read(); }

TetMesh readTetGen(const std::string& nodeOrElePath) {
  const std::string ext = lowerExtension(nodeOrElePath);
  if (ext != ".node" && ext != ".ele")
    throw Error(nodeOrElePath + ":0: expected a TetGen .node or .ele file");
  const std::string base = nodeOrElePath.substr(0, nodeOrElePath.size() - ext.size());
  TetMesh mesh;
  const std::int64_t first = readTetGenNodes(base + ".node", mesh.nodes);
  readTetGenElements(base + ".ele", base + ".node", first, mesh);
  return mesh;
}

TetMesh readMeshFile(const std::string& path) {
  const std::string ext = lowerExtension(path);
  if (ext == ".msh") return readGmsh(path);
  if (ext == ".node" || ext == ".ele") return readTetGen(path);
  throw Error(path + ":0: unknown mesh file extension " +
              (ext.empty() ? "(none)" : "'" + ext + "'") + " (expected .msh, .node or .ele)");
}

TetMesh meshGeoWithGmsh(const std::string& geoPath, double size, const std::string& workDir) {
  if (!std::isfinite(size) || !(size > 0.0)) {
    std::ostringstream s;
    s << geoPath << ":0: mesh size must be a finite length > 0 (got " << size << ")";
    throw Error(s.str());
  }
  if (!std::ifstream(geoPath)) throw Error(geoPath + ":0: cannot open file");
  std::error_code ec;
  fs::create_directories(workDir, ec);
  if (ec) throw Error(workDir + ":0: cannot create directory: " + ec.message());
  const std::string stem = fs::path(geoPath).stem().string();
  const std::string msh = (fs::path(workDir) / (stem + ".msh")).string();
  const std::string log = (fs::path(workDir) / (stem + ".gmsh.log")).string();
  fs::remove(msh, ec);  // never read a stale result if gmsh writes nothing
  std::ostringstream cmd;
  cmd.imbue(std::locale::classic());  // "0.5", never "0,5"
  cmd.precision(17);
  cmd << "gmsh " << shellQuote(geoPath) << " -3 -clmax " << size << " -format msh41 -o "
      << shellQuote(msh) << " < /dev/null > " << shellQuote(log) << " 2>&1";
  const int status = std::system(cmd.str().c_str());
  if (status == -1) throw Error(geoPath + ":0: could not start a shell to run gmsh");
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  if (code != 0)
    throw Error(geoPath + ":0: gmsh failed with exit status " + str(code) +
                (code == 127 ? " (is gmsh installed and on PATH?)" : firstGmshError(log)) +
                "; see " + log);
  TetMesh mesh = readGmsh(msh);
  if (mesh.tets.empty())
    throw Error(geoPath + ":0: gmsh produced no tetrahedra (no volume in the .geo?); see " + log);
  return mesh;
}

}  // namespace bf::io
