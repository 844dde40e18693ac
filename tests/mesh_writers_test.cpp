// Mesh writers: every file is written, then parsed back by the small readers below (not compared
// with a stored copy of the output), and checked for the geometry and data it must carry.
#include <gtest/gtest.h>

#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "bullet_fracture/error.h"
#include "bullet_fracture/io/mesh_writers.h"
#include "bullet_fracture/tet_mesh.h"
#include "support/helpers.h"
#include "support/scratch_dir.h"

namespace {

namespace fs = std::filesystem;
using bf::Tet;
using bf::Tri;
using bf::Vec3;

std::string readAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// Whitespace-separated tokens of `text`.
std::vector<std::string> tokens(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string t; in >> t;) out.push_back(t);
  return out;
}

// from_chars: locale-independent, and it accepts "nan"/"inf" (istream >> double does not).
double toDouble(const std::string& s) {
  double v = 0.0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (r.ec != std::errc() || r.ptr != s.data() + s.size()) ADD_FAILURE() << "not a number: " << s;
  return v;
}

long long toInt(const std::string& s) {
  long long v = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (r.ec != std::errc() || r.ptr != s.data() + s.size()) ADD_FAILURE() << "not an integer: " << s;
  return v;
}

/// A triangle soup read back from a file: positions and 0-based faces.
struct Surface {
  std::vector<Vec3> v;
  std::vector<Tri> f;
};

/// Signed volume enclosed by the triangles (divergence theorem): positive iff wound outward.
double enclosedVolume(const Surface& s) {
  double sixV = 0.0;
  for (const Tri& t : s.f) sixV += s.v[t[0]].dot(s.v[t[1]].cross(s.v[t[2]]));
  return sixV / 6.0;
}

/// Every directed edge occurs once and its reverse once: closed, consistently oriented.
void expectClosedAndOriented(const Surface& s) {
  std::map<std::pair<int, int>, int> directed;
  for (const Tri& t : s.f)
    for (int k = 0; k < 3; ++k) ++directed[{t[k], t[(k + 1) % 3]}];
  int bad = 0;
  for (const auto& [edge, count] : directed) {
    const auto back = directed.find({edge.second, edge.first});
    if (count != 1 || back == directed.end() || back->second != 1) ++bad;
  }
  EXPECT_EQ(bad, 0) << "edges not shared by exactly two oppositely oriented faces";
}

void expectFacesInRange(const Surface& s) {
  for (const Tri& t : s.f)
    for (const auto i : t) {
      ASSERT_GE(i, 0);
      ASSERT_LT(i, static_cast<int>(s.v.size()));
    }
}

Surface parseObj(const std::string& text, std::string* objectName, std::string* groupName) {
  Surface s;
  std::istringstream in(text);
  int line = 0;
  for (std::string l; std::getline(in, l);) {
    ++line;
    const std::vector<std::string> t = tokens(l);
    if (t.empty() || t[0][0] == '#') continue;
    if (t[0] == "v") {
      EXPECT_EQ(t.size(), 4u) << "line " << line;
      if (t.size() == 4) s.v.emplace_back(toDouble(t[1]), toDouble(t[2]), toDouble(t[3]));
    } else if (t[0] == "f") {
      EXPECT_EQ(t.size(), 4u) << "line " << line;
      if (t.size() != 4) continue;
      Tri f;
      for (int k = 0; k < 3; ++k) {
        const long long one = toInt(t[k + 1]);
        EXPECT_GE(one, 1) << "OBJ indices are 1-based, line " << line;
        f[k] = static_cast<int>(one - 1);
      }
      s.f.push_back(f);
    } else if (t[0] == "o" && t.size() == 2) {
      *objectName = t[1];
    } else if (t[0] == "g" && t.size() == 2) {
      *groupName = t[1];
    } else {
      ADD_FAILURE() << "unexpected OBJ line " << line << ": " << l;
    }
  }
  return s;
}

Surface parsePly(const std::string& text) {
  std::istringstream in(text);
  std::string l;
  std::getline(in, l);
  EXPECT_EQ(l, "ply");
  std::getline(in, l);
  EXPECT_EQ(l, "format ascii 1.0");
  long long nv = -1, nf = -1;
  std::vector<std::string> props;
  while (std::getline(in, l) && l != "end_header") {
    const std::vector<std::string> t = tokens(l);
    if (t.empty() || t[0] == "comment") continue;
    if (t[0] == "element" && t.size() == 3 && t[1] == "vertex") nv = toInt(t[2]);
    else if (t[0] == "element" && t.size() == 3 && t[1] == "face") nf = toInt(t[2]);
    else if (t[0] == "property") props.push_back(l);
    else ADD_FAILURE() << "unexpected PLY header line: " << l;
  }
  EXPECT_EQ(l, "end_header");
  const std::vector<std::string> wantProps = {"property double x", "property double y",
                                              "property double z",
                                              "property list uchar int vertex_indices"};
  EXPECT_EQ(props, wantProps);
  Surface s;
  for (long long i = 0; i < nv && std::getline(in, l); ++i) {
    const std::vector<std::string> t = tokens(l);
    EXPECT_EQ(t.size(), 3u);
    if (t.size() == 3) s.v.emplace_back(toDouble(t[0]), toDouble(t[1]), toDouble(t[2]));
  }
  for (long long i = 0; i < nf && std::getline(in, l); ++i) {
    const std::vector<std::string> t = tokens(l);
    EXPECT_EQ(t.size(), 4u);
    if (t.size() != 4) continue;
    EXPECT_EQ(t[0], "3");
    s.f.push_back({static_cast<int>(toInt(t[1])), static_cast<int>(toInt(t[2])),
                   static_cast<int>(toInt(t[3]))});
  }
  EXPECT_EQ(static_cast<long long>(s.v.size()), nv);
  EXPECT_EQ(static_cast<long long>(s.f.size()), nf);
  EXPECT_FALSE(std::getline(in, l) && !tokens(l).empty()) << "data after the last face";
  return s;
}

std::string xmlUnescape(const std::string& s) {
  static const std::pair<const char*, char> kEntities[] = {
      {"&amp;", '&'}, {"&lt;", '<'}, {"&gt;", '>'}, {"&quot;", '"'}, {"&apos;", '\''}};
  std::string out;
  for (std::size_t i = 0; i < s.size();) {
    bool matched = false;
    for (const auto& [entity, c] : kEntities)
      if (s.compare(i, std::char_traits<char>::length(entity), entity) == 0) {
        out += c;
        i += std::char_traits<char>::length(entity);
        matched = true;
        break;
      }
    if (!matched) out += s[i++];
  }
  return out;
}

/// One XML element as seen by the scanner: name, attributes, parent, text up to the next tag.
struct XmlElement {
  std::string name, parent, text;
  std::map<std::string, std::string> attr;
};

/// A minimal XML scan: checks tags nest and close, returns the elements in document order.
std::vector<XmlElement> scanXml(const std::string& doc) {
  std::vector<XmlElement> out;
  std::vector<std::string> open;
  std::size_t pos = 0;
  while ((pos = doc.find('<', pos)) != std::string::npos) {
    const std::size_t end = doc.find('>', pos);
    if (end == std::string::npos) {
      ADD_FAILURE() << "unterminated tag";
      break;
    }
    std::string tag = doc.substr(pos + 1, end - pos - 1);
    pos = end + 1;
    if (tag[0] == '?') continue;  // the <?xml ...?> declaration
    if (tag[0] == '/') {
      EXPECT_FALSE(open.empty()) << "stray </" << tag << ">";
      if (open.empty()) continue;
      EXPECT_EQ(tag.substr(1), open.back()) << "mismatched closing tag";
      open.pop_back();
      continue;
    }
    const bool selfClosing = tag.back() == '/';
    if (selfClosing) tag.pop_back();
    XmlElement e;
    std::size_t i = tag.find_first_of(" \t\n");
    e.name = tag.substr(0, i);
    e.parent = open.empty() ? "" : open.back();
    while (i != std::string::npos && (i = tag.find_first_not_of(" \t\n", i)) != std::string::npos) {
      const std::size_t eq = tag.find("=\"", i);
      const std::size_t close = eq == std::string::npos ? eq : tag.find('"', eq + 2);
      if (close == std::string::npos) {
        ADD_FAILURE() << "bad attribute in <" << tag << ">";
        break;
      }
      e.attr[tag.substr(i, eq - i)] = xmlUnescape(tag.substr(eq + 2, close - eq - 2));
      i = close + 1;
    }
    e.text = doc.substr(pos, doc.find('<', pos) - pos);
    if (!selfClosing) open.push_back(e.name);
    out.push_back(e);
  }
  EXPECT_TRUE(open.empty()) << "unclosed element <" << (open.empty() ? "" : open.back()) << ">";
  return out;
}

/// The DataArray named `name` under `parent`; fails the test if there is not exactly one.
const XmlElement* dataArray(const std::vector<XmlElement>& doc, const std::string& parent,
                            const std::string& name) {
  const XmlElement* found = nullptr;
  for (const XmlElement& e : doc)
    if (e.name == "DataArray" && e.parent == parent && e.attr.count("Name") &&
        e.attr.at("Name") == name) {
      EXPECT_EQ(found, nullptr) << "two DataArrays named " << name;
      found = &e;
    }
  EXPECT_NE(found, nullptr) << "no DataArray " << name << " in " << parent;
  return found;
}

const XmlElement* element(const std::vector<XmlElement>& doc, const std::string& name) {
  for (const XmlElement& e : doc)
    if (e.name == name) return &e;
  ADD_FAILURE() << "no <" << name << ">";
  return nullptr;
}

std::vector<double> doubles(const XmlElement& e) {
  std::vector<double> out;
  for (const std::string& t : tokens(e.text)) out.push_back(toDouble(t));
  return out;
}

std::vector<long long> ints(const XmlElement& e) {
  std::vector<long long> out;
  for (const std::string& t : tokens(e.text)) out.push_back(toInt(t));
  return out;
}

void expectNear(const std::vector<double>& got, const std::vector<double>& want, double rel) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i)
    ASSERT_LE(std::abs(got[i] - want[i]), rel * std::abs(want[i])) << "value " << i;
}

/// Runs `write` and expects a bf::Error naming `path` and saying it cannot be written.
template <class F>
void expectCannotWrite(const std::string& path, F write) {
  try {
    write();
    ADD_FAILURE() << "no error writing " << path;
  } catch (const bf::Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(path), std::string::npos) << what;
    EXPECT_NE(what.find("cannot write"), std::string::npos) << what;
  }
}

/// Each test gets its own empty folder, removed afterwards.
class MeshWritersTest : public ::testing::Test {
 protected:
  std::string file(const std::string& name) const { return (dir_ / name).string(); }

  bf::test::ScratchDir scratch_{"bf_writers"};
  fs::path dir_ = scratch_.path();
};

class MeshWritersSurface : public MeshWritersTest {};
class MeshWritersVtu : public MeshWritersTest {};
class MeshWritersPvd : public MeshWritersTest {};
class MeshWritersErrors : public MeshWritersTest {};

const Vec3 kBoxSize(0.3, 0.5, 0.7);
constexpr double kBoxVolume = 0.3 * 0.5 * 0.7;

TEST_F(MeshWritersSurface, ObjOfBoxBoundaryIsClosedOutwardAndExact) {
  // Jittered interior nodes: positions with full mantissas, surface unchanged.
  const bf::TetMesh m = bf::test::irregularBox(kBoxSize, {2, 3, 4}, 0.3, 7u);
  const std::vector<Tri> faces = bf::boundaryFaces(m.tets);
  ASSERT_EQ(faces.size(), 2u * 2 * (2 * 3 + 3 * 4 + 2 * 4));
  const std::string path = file("box.obj");
  bf::io::writeObj(path, m.nodes, faces, "box");
  const std::string text = readAll(path);
  EXPECT_EQ(text.substr(0, 2), "# ");
  std::string o, g;
  const Surface s = parseObj(text, &o, &g);
  EXPECT_EQ(o, "box");
  EXPECT_EQ(g, "box");
  ASSERT_EQ(static_cast<int>(s.v.size()), m.nodeCount());
  ASSERT_EQ(s.f.size(), faces.size());
  expectFacesInRange(s);
  for (int i = 0; i < m.nodeCount(); ++i)
    for (int a = 0; a < 3; ++a) ASSERT_EQ(s.v[i][a], m.nodes(a, i)) << "node " << i;  // exact
  EXPECT_EQ(s.f, faces);
  expectClosedAndOriented(s);
  EXPECT_NEAR(enclosedVolume(s), kBoxVolume, 1e-12 * kBoxVolume);
}

TEST_F(MeshWritersSurface, ObjOfFaceSubsetKeepsAllPositionsAndIndices) {
  const bf::TetMesh m = bf::makeBoxMesh(kBoxSize, {1, 1, 2});
  const std::vector<Tri> all = bf::boundaryFaces(m.tets);
  const std::vector<Tri> some(all.begin() + 3, all.begin() + 9);
  const std::string path = file("part.obj");
  bf::io::writeObj(path, m.nodes, some, "left part");
  std::string o, g;
  const Surface s = parseObj(readAll(path), &o, &g);
  EXPECT_EQ(o, "left_part") << "a space would split the OBJ group name";
  EXPECT_EQ(static_cast<int>(s.v.size()), m.nodeCount());
  EXPECT_EQ(s.f, some);
  expectFacesInRange(s);
}

TEST_F(MeshWritersSurface, PlyHeaderCountsAndEnclosedVolume) {
  const bf::TetMesh m = bf::test::irregularBox(kBoxSize, {3, 2, 2}, 0.3, 11u);
  const std::vector<Tri> faces = bf::boundaryFaces(m.tets);
  const std::string path = file("box.ply");
  bf::io::writePly(path, m.nodes, faces);
  const Surface s = parsePly(readAll(path));
  ASSERT_EQ(static_cast<int>(s.v.size()), m.nodeCount());
  ASSERT_EQ(s.f, faces);
  expectFacesInRange(s);
  for (int i = 0; i < m.nodeCount(); ++i)
    for (int a = 0; a < 3; ++a) ASSERT_EQ(s.v[i][a], m.nodes(a, i)) << "node " << i;
  expectClosedAndOriented(s);
  EXPECT_NEAR(enclosedVolume(s), kBoxVolume, 1e-12 * kBoxVolume);
}

/// An OBJ written with crack flags, read back: faces per group, and the material each group
/// uses ("usemtl" must follow its "g" line before any face).
struct GroupedObj {
  std::string object, mtllib;
  std::vector<Vec3> v;
  std::map<std::string, std::vector<Tri>> groups;
  std::map<std::string, std::string> material;  // group -> usemtl
  std::vector<std::string> order;               // groups in file order
};

GroupedObj parseGroupedObj(const std::string& text) {
  GroupedObj o;
  std::istringstream in(text);
  std::string group, mtl;
  int line = 0;
  for (std::string l; std::getline(in, l);) {
    ++line;
    const std::vector<std::string> t = tokens(l);
    if (t.empty() || t[0][0] == '#') continue;
    if (t[0] == "v" && t.size() == 4) {
      o.v.emplace_back(toDouble(t[1]), toDouble(t[2]), toDouble(t[3]));
    } else if (t[0] == "f" && t.size() == 4) {
      EXPECT_FALSE(group.empty()) << "face outside a group, line " << line;
      EXPECT_EQ(o.material[group], mtl) << "face before its group's usemtl, line " << line;
      o.groups[group].push_back({static_cast<int>(toInt(t[1]) - 1),
                                 static_cast<int>(toInt(t[2]) - 1),
                                 static_cast<int>(toInt(t[3]) - 1)});
    } else if (t[0] == "o" && t.size() == 2) {
      o.object = t[1];
    } else if (t[0] == "g" && t.size() == 2) {
      group = t[1];
      mtl.clear();
      EXPECT_EQ(o.groups.count(group), 0u) << "group " << group << " opened twice";
      o.groups[group];
      o.order.push_back(group);
    } else if (t[0] == "usemtl" && t.size() == 2) {
      mtl = t[1];
      o.material[group] = mtl;
    } else if (t[0] == "mtllib" && t.size() == 2) {
      EXPECT_TRUE(o.v.empty()) << "mtllib after the vertices";
      o.mtllib = t[1];
    } else {
      ADD_FAILURE() << "unexpected OBJ line " << line << ": " << l;
    }
  }
  return o;
}

// Flags for a box surface: every third face a "crack" face.
std::vector<std::uint8_t> someCracks(std::size_t n) {
  std::vector<std::uint8_t> flags(n, 0);
  for (std::size_t f = 0; f < n; f += 3) flags[f] = 1;
  return flags;
}

TEST_F(MeshWritersSurface, ObjWithCrackFlagsPutsCrackFacesInTheirOwnGroup) {
  const bf::TetMesh m = bf::test::irregularBox(kBoxSize, {2, 2, 3}, 0.3, 5u);
  const std::vector<Tri> faces = bf::boundaryFaces(m.tets);
  const std::vector<std::uint8_t> flags = someCracks(faces.size());
  std::vector<Tri> wantSurface, wantCrack;
  for (std::size_t f = 0; f < faces.size(); ++f) (flags[f] ? wantCrack : wantSurface).push_back(faces[f]);
  ASSERT_FALSE(wantCrack.empty());
  ASSERT_FALSE(wantSurface.empty());
  const std::string path = file("cracked.obj");
  bf::io::writeObj(path, m.nodes, faces, "my body", &flags, "fracture.mtl");
  const GroupedObj o = parseGroupedObj(readAll(path));
  EXPECT_EQ(o.object, "my_body");
  EXPECT_EQ(o.mtllib, "fracture.mtl");
  EXPECT_EQ(static_cast<int>(o.v.size()), m.nodeCount());
  EXPECT_EQ(o.order, (std::vector<std::string>{"surface", "crack"}));
  EXPECT_EQ(o.material.at("surface"), "surface");
  EXPECT_EQ(o.material.at("crack"), "crack");
  EXPECT_EQ(o.groups.at("surface"), wantSurface);  // each group keeps the input order
  EXPECT_EQ(o.groups.at("crack"), wantCrack);
  // Together they are still the whole closed surface.
  Surface all{o.v, wantSurface};
  all.f.insert(all.f.end(), wantCrack.begin(), wantCrack.end());
  expectClosedAndOriented(all);
  EXPECT_NEAR(enclosedVolume(all), kBoxVolume, 1e-12 * kBoxVolume);
}

TEST_F(MeshWritersSurface, ObjLeavesAnEmptyGroupOutAndMtllibIsOptional) {
  const bf::TetMesh m = bf::makeBoxMesh(kBoxSize, {1, 1, 1});
  const std::vector<Tri> faces = bf::boundaryFaces(m.tets);
  const std::string path = file("flags.obj");
  const std::vector<std::uint8_t> none(faces.size(), 0), every(faces.size(), 1);
  bf::io::writeObj(path, m.nodes, faces, "b", &none);
  GroupedObj o = parseGroupedObj(readAll(path));
  EXPECT_EQ(o.mtllib, "");
  EXPECT_EQ(o.order, std::vector<std::string>{"surface"});
  EXPECT_EQ(o.groups.at("surface"), faces);
  bf::io::writeObj(path, m.nodes, faces, "b", &every);
  o = parseGroupedObj(readAll(path));
  EXPECT_EQ(o.order, std::vector<std::string>{"crack"});
  EXPECT_EQ(o.groups.at("crack"), faces);
  EXPECT_EQ(o.material.at("crack"), "crack");
}

TEST_F(MeshWritersSurface, CrackMtlDefinesBothMaterials) {
  const std::string path = file("fracture.mtl");
  bf::io::writeCrackMtl(path);
  std::map<std::string, std::vector<double>> kd;
  std::istringstream in(readAll(path));
  std::string current;
  for (std::string l; std::getline(in, l);) {
    const std::vector<std::string> t = tokens(l);
    if (t.size() == 2 && t[0] == "newmtl") current = t[1];
    if (t.size() == 4 && t[0] == "Kd")
      for (int c = 1; c < 4; ++c) kd[current].push_back(toDouble(t[c]));
  }
  ASSERT_EQ(kd.size(), 2u);
  ASSERT_EQ(kd["surface"].size(), 3u);
  ASSERT_EQ(kd["crack"].size(), 3u);
  EXPECT_NE(kd["surface"], kd["crack"]) << "the two must be told apart";
}

TEST_F(MeshWritersSurface, PlyWithCrackFlagsHasAPerFaceCrackProperty) {
  const bf::TetMesh m = bf::test::irregularBox(kBoxSize, {2, 1, 2}, 0.3, 9u);
  const std::vector<Tri> faces = bf::boundaryFaces(m.tets);
  const std::vector<std::uint8_t> flags = someCracks(faces.size());
  const std::string path = file("cracked.ply");
  bf::io::writePly(path, m.nodes, faces, &flags);
  std::istringstream in(readAll(path));
  std::vector<std::string> props;
  long long nv = -1, nf = -1;
  std::string l;
  while (std::getline(in, l) && l != "end_header") {
    const std::vector<std::string> t = tokens(l);
    if (t.size() == 3 && t[0] == "element") (t[1] == "vertex" ? nv : nf) = toInt(t[2]);
    if (!t.empty() && t[0] == "property") props.push_back(l);
  }
  const std::vector<std::string> wantProps = {
      "property double x", "property double y", "property double z",
      "property list uchar int vertex_indices", "property uchar crack"};
  EXPECT_EQ(props, wantProps);
  ASSERT_EQ(nv, m.nodeCount());
  ASSERT_EQ(nf, static_cast<long long>(faces.size()));
  for (long long i = 0; i < nv; ++i) std::getline(in, l);
  std::size_t cracks = 0;
  for (std::size_t f = 0; f < faces.size(); ++f) {
    ASSERT_TRUE(std::getline(in, l));
    const std::vector<std::string> t = tokens(l);
    ASSERT_EQ(t.size(), 5u) << l;
    EXPECT_EQ(t[0], "3");
    EXPECT_EQ((Tri{static_cast<int>(toInt(t[1])), static_cast<int>(toInt(t[2])),
                   static_cast<int>(toInt(t[3]))}),
              faces[f]);
    EXPECT_EQ(toInt(t[4]), flags[f]) << "face " << f;
    cracks += toInt(t[4]) == 1;
  }
  EXPECT_EQ(cracks, faces.size() / 3 + (faces.size() % 3 != 0));
}

TEST_F(MeshWritersErrors, CrackFlagsOfTheWrongSizeThrow) {
  const bf::TetMesh m = bf::makeBoxMesh(kBoxSize, {1, 1, 1});
  const std::vector<Tri> faces = bf::boundaryFaces(m.tets);
  const std::vector<std::uint8_t> shortFlags(faces.size() - 1, 0);
  const std::string obj = file("bad.obj"), ply = file("bad.ply");
  EXPECT_THROW(bf::io::writeObj(obj, m.nodes, faces, "b", &shortFlags), bf::Error);
  EXPECT_THROW(bf::io::writePly(ply, m.nodes, faces, &shortFlags), bf::Error);
  EXPECT_FALSE(fs::exists(obj));
  EXPECT_FALSE(fs::exists(ply));
}

TEST_F(MeshWritersVtu, MeshAndFieldsRoundTrip) {
  const bf::TetMesh m = bf::test::irregularBox(kBoxSize, {2, 2, 3}, 0.3, 3u);
  const int nc = m.tetCount(), np = m.nodeCount();
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  bf::io::Field damage{"damage", 1, {}}, displacement{"displacement", 3, {}};
  // Values over many decades, so both the exponent and the digits are exercised.
  for (int e = 0; e < nc; ++e) damage.values.push_back(u(rng) * std::pow(10.0, (e % 40) - 20));
  for (int i = 0; i < 3 * np; ++i) displacement.values.push_back(u(rng) * 1e-3);
  const std::string path = file("frame.vtu");
  bf::io::writeVtu(path, m.nodes, m.tets, {damage}, {displacement});

  const std::vector<XmlElement> doc = scanXml(readAll(path));
  const XmlElement* root = element(doc, "VTKFile");
  ASSERT_NE(root, nullptr);
  EXPECT_EQ(root->attr.at("type"), "UnstructuredGrid");
  EXPECT_EQ(root->attr.at("version"), "0.1");
  EXPECT_EQ(root->attr.at("byte_order"), "LittleEndian");
  const XmlElement* piece = element(doc, "Piece");
  ASSERT_NE(piece, nullptr);
  EXPECT_EQ(toInt(piece->attr.at("NumberOfPoints")), np);
  EXPECT_EQ(toInt(piece->attr.at("NumberOfCells")), nc);
  for (const XmlElement& e : doc)
    if (e.name == "DataArray") {
      EXPECT_EQ(e.attr.at("format"), "ascii");
    }

  const XmlElement* points = nullptr;
  for (const XmlElement& e : doc)
    if (e.name == "DataArray" && e.parent == "Points") points = &e;
  ASSERT_NE(points, nullptr);
  EXPECT_EQ(points->attr.at("type"), "Float64");
  EXPECT_EQ(points->attr.at("NumberOfComponents"), "3");
  const std::vector<double> xyz = doubles(*points);
  ASSERT_EQ(xyz.size(), 3u * np);
  for (int i = 0; i < np; ++i)
    for (int a = 0; a < 3; ++a) ASSERT_EQ(xyz[3 * i + a], m.nodes(a, i));

  const XmlElement* conn = dataArray(doc, "Cells", "connectivity");
  const XmlElement* offsets = dataArray(doc, "Cells", "offsets");
  const XmlElement* types = dataArray(doc, "Cells", "types");
  ASSERT_TRUE(conn && offsets && types);
  EXPECT_EQ(conn->attr.at("type"), "Int64");
  EXPECT_EQ(offsets->attr.at("type"), "Int64");
  EXPECT_EQ(types->attr.at("type"), "UInt8");
  std::vector<long long> wantConn, wantOffsets;
  for (int e = 0; e < nc; ++e) {
    for (int k = 0; k < 4; ++k) wantConn.push_back(m.tets[e][k]);
    wantOffsets.push_back(4LL * (e + 1));
  }
  EXPECT_EQ(ints(*conn), wantConn);
  EXPECT_EQ(ints(*offsets), wantOffsets);
  EXPECT_EQ(ints(*types), std::vector<long long>(nc, 10));

  const XmlElement* d = dataArray(doc, "CellData", "damage");
  const XmlElement* x = dataArray(doc, "PointData", "displacement");
  ASSERT_TRUE(d && x);
  EXPECT_EQ(d->attr.at("type"), "Float64");
  EXPECT_EQ(d->attr.at("NumberOfComponents"), "1");
  EXPECT_EQ(x->attr.at("NumberOfComponents"), "3");
  expectNear(doubles(*d), damage.values, 1e-15);
  expectNear(doubles(*x), displacement.values, 1e-15);
}

TEST_F(MeshWritersVtu, NonFiniteValuesAreWrittenAsNanAndInf) {
  const bf::TetMesh m = bf::makeBoxMesh(kBoxSize, {1, 1, 1});
  ASSERT_EQ(m.tetCount(), 6);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const bf::io::Field f{"stress<&>", 1, {1.5, nan, inf, -inf, -nan, 0.0}};
  const std::string path = file("bad.vtu");
  bf::io::writeVtu(path, m.nodes, m.tets, {f});
  const std::vector<XmlElement> doc = scanXml(readAll(path));
  const XmlElement* e = dataArray(doc, "CellData", "stress<&>");
  ASSERT_NE(e, nullptr);
  const std::vector<std::string> want = {"1.5", "nan", "inf", "-inf", "nan", "0"};
  EXPECT_EQ(tokens(e->text), want);
  const std::vector<double> v = doubles(*e);
  ASSERT_EQ(v.size(), 6u);
  EXPECT_TRUE(std::isnan(v[1]) && std::isnan(v[4]));
  EXPECT_TRUE(std::isinf(v[2]) && !std::signbit(v[2]));
  EXPECT_TRUE(std::isinf(v[3]) && std::signbit(v[3]));
  // The arrays after the bad values are intact.
  const XmlElement* types = dataArray(doc, "Cells", "types");
  ASSERT_NE(types, nullptr);
  EXPECT_EQ(ints(*types), std::vector<long long>(6, 10));
}

TEST_F(MeshWritersVtu, HundredThousandTetsIsQuick) {
  const bf::TetMesh m = bf::makeBoxMesh(Vec3(1, 1, 1), {30, 30, 19});
  ASSERT_GE(m.tetCount(), 100000);
  const bf::io::Field s{"s", 1, std::vector<double>(m.tets.size(), 0.1234567890123)};
  const bf::io::Field v{"v", 3, std::vector<double>(3 * m.nodes.cols(), -9.87654321e-7)};
  const std::string path = file("big.vtu");
  const auto t0 = std::chrono::steady_clock::now();
  bf::io::writeVtu(path, m.nodes, m.tets, {s}, {v});
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  // Generous bound (sanitizer and debug builds are slow); a per-value flush would be far worse.
  EXPECT_LT(seconds, 10.0);
  const std::vector<XmlElement> doc = scanXml(readAll(path));
  const XmlElement* piece = element(doc, "Piece");
  ASSERT_NE(piece, nullptr);
  EXPECT_EQ(toInt(piece->attr.at("NumberOfCells")), m.tetCount());
  const XmlElement* offsets = dataArray(doc, "Cells", "offsets");
  ASSERT_NE(offsets, nullptr);
  EXPECT_EQ(ints(*offsets).back(), 4LL * m.tetCount());
}

TEST_F(MeshWritersVtu, WrongFieldSizeThrowsNamingTheField) {
  const bf::TetMesh m = bf::makeBoxMesh(kBoxSize, {1, 1, 1});
  const std::string path = file("wrong.vtu");
  const bf::io::Field stress{"vonMises", 1, std::vector<double>(5, 0.0)};  // 6 tets
  try {
    bf::io::writeVtu(path, m.nodes, m.tets, {stress});
    ADD_FAILURE() << "no error for a cell field of 5 values on 6 tets";
  } catch (const bf::Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("vonMises"), std::string::npos) << what;
    EXPECT_NE(what.find("6"), std::string::npos) << what;
    EXPECT_NE(what.find("got 5"), std::string::npos) << what;
    EXPECT_NE(what.find(path), std::string::npos) << what;
  }
  const bf::io::Field vel{"velocity", 3, std::vector<double>(m.nodes.cols(), 0.0)};
  try {
    bf::io::writeVtu(path, m.nodes, m.tets, {}, {vel});
    ADD_FAILURE() << "no error for a 3-component point field with one value per node";
  } catch (const bf::Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("velocity"), std::string::npos) << what;
    EXPECT_NE(what.find("24"), std::string::npos) << what;  // 3 x 8 nodes
    EXPECT_NE(what.find("got 8"), std::string::npos) << what;
  }
  EXPECT_FALSE(fs::exists(path)) << "nothing is written when a field is wrong";
}

TEST_F(MeshWritersPvd, ListsEntriesInInsertionOrderAndRewrites) {
  const std::string path = file("run.pvd");
  bf::io::PvdSeries series(path);
  const std::vector<std::pair<double, std::string>> added = {
      {0.0, "frame_0000.vtu"}, {1.0 / 3.0, "frame_0001.vtu"}, {0.125, "a&b/frame_0002.vtu"}};
  for (std::size_t n = 0; n < added.size(); ++n) {
    series.add(added[n].first, added[n].second);
    series.write();
    const std::vector<XmlElement> doc = scanXml(readAll(path));
    const XmlElement* root = element(doc, "VTKFile");
    ASSERT_NE(root, nullptr);
    EXPECT_EQ(root->attr.at("type"), "Collection");
    std::vector<const XmlElement*> sets;
    for (const XmlElement& e : doc)
      if (e.name == "DataSet") {
        EXPECT_EQ(e.parent, "Collection");
        sets.push_back(&e);
      }
    ASSERT_EQ(sets.size(), n + 1) << "the whole index is rewritten on each write()";
    for (std::size_t i = 0; i <= n; ++i) {
      EXPECT_EQ(toDouble(sets[i]->attr.at("timestep")), added[i].first);
      EXPECT_EQ(sets[i]->attr.at("file"), added[i].second);
      EXPECT_EQ(sets[i]->attr.at("group"), "");
      EXPECT_EQ(sets[i]->attr.at("part"), "0");
    }
  }
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  EXPECT_THROW(series.add(std::numeric_limits<double>::infinity(), "x.vtu"), bf::Error);
}

TEST_F(MeshWritersErrors, MissingDirectoryThrowsNamingThePath) {
  const bf::TetMesh m = bf::makeBoxMesh(kBoxSize, {1, 1, 1});
  const std::vector<Tri> faces = bf::boundaryFaces(m.tets);
  const std::string obj = file("no_such_dir/a.obj"), ply = file("no_such_dir/a.ply"),
                    vtu = file("no_such_dir/a.vtu"), pvd = file("no_such_dir/a.pvd");
  expectCannotWrite(obj, [&] { bf::io::writeObj(obj, m.nodes, faces); });
  expectCannotWrite(ply, [&] { bf::io::writePly(ply, m.nodes, faces); });
  expectCannotWrite(vtu, [&] { bf::io::writeVtu(vtu, m.nodes, m.tets); });
  bf::io::PvdSeries series(pvd);
  series.add(0.0, "a.vtu");
  expectCannotWrite(pvd, [&] { series.write(); });
}

TEST_F(MeshWritersErrors, FullDeviceThrowsOnWriteOrClose) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "no /dev/full";
  const bf::TetMesh m = bf::makeBoxMesh(kBoxSize, {1, 1, 1});
  // Small output: it sits in the stdio buffer, so only the flush in fclose can fail.
  expectCannotWrite("/dev/full",
                    [&] { bf::io::writeObj("/dev/full", m.nodes, bf::boundaryFaces(m.tets)); });
}

TEST_F(MeshWritersErrors, OutOfRangeIndexThrows) {
  const bf::TetMesh m = bf::makeBoxMesh(kBoxSize, {1, 1, 1});
  const std::string path = file("bad.obj");
  EXPECT_THROW(bf::io::writeObj(path, m.nodes, {Tri{0, 1, 8}}), bf::Error);
  EXPECT_THROW(bf::io::writePly(path, m.nodes, {Tri{-1, 1, 2}}), bf::Error);
  EXPECT_THROW(bf::io::writeVtu(path, m.nodes, {Tet{0, 1, 2, 9}}), bf::Error);
  EXPECT_FALSE(fs::exists(path));
}

}  // namespace
