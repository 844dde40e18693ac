#include "scene/scene.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <set>
#include <sstream>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "bullet_fracture/error.h"
#include "bullet_fracture/material.h"
#include "scene/hollow_mesh.h"

namespace bf::scene {

namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

// ---- Key paths and typed accessors -------------------------------------------------------
// Every accessor takes the full key path so that every message names it; nlohmann's own
// exceptions (which do not know the path) are never allowed to escape.

std::string join(const std::string& path, const std::string& key) {
  return path.empty() ? key : path + "." + key;
}

std::string item(const std::string& path, std::size_t i) {
  return path + "[" + std::to_string(i) + "]";
}

// The value as written, shortened, for "(got ...)".
std::string shown(const json& j) {
  std::string s = j.dump();
  if (s.size() > 40) s = s.substr(0, 37) + "...";
  return s;
}

[[noreturn]] void fail(const std::string& path, const std::string& rule) {
  throw Error(path + ": " + rule);
}

[[noreturn]] void failGot(const std::string& path, const std::string& rule, const json& j) {
  fail(path, rule + " (got " + shown(j) + ")");
}

void requireObject(const json& j, const std::string& path) {
  if (!j.is_object()) failGot(path.empty() ? std::string("scene") : path, "must be an object", j);
}

// Rejects keys outside `allowed`: a misspelt key must not be silently ignored.
void checkKeys(const json& obj, const std::string& path,
               std::initializer_list<const char*> allowed) {
  for (auto it = obj.begin(); it != obj.end(); ++it) {
    bool ok = false;
    for (const char* a : allowed) ok = ok || it.key() == a;
    if (ok) continue;
    std::string list;
    for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
    fail(join(path, it.key()), "unknown key (allowed here: " + list + ")");
  }
}

// A finite number. Bools are not numbers in nlohmann::json, so `true` is rejected too.
double number(const json& j, const std::string& path) {
  if (!j.is_number()) failGot(path, "must be a number", j);
  const double v = j.get<double>();
  if (!std::isfinite(v)) failGot(path, "must be a finite number", j);
  return v;
}

double positive(const json& j, const std::string& path, const std::string& unit) {
  const double v = number(j, path);
  if (!(v > 0.0)) failGot(path, "must be positive, " + unit, j);
  return v;
}

double nonNegative(const json& j, const std::string& path, const std::string& unit) {
  const double v = number(j, path);
  if (!(v >= 0.0)) failGot(path, "must be non-negative, " + unit, j);
  return v;
}

// An integer-valued number in [lo, hi] (2.0 is accepted, 2.5 is not).
long long integer(const json& j, const std::string& path, long long lo, long long hi) {
  const double v = number(j, path);
  if (std::floor(v) != v) failGot(path, "must be an integer", j);
  if (v < static_cast<double>(lo)) failGot(path, "must be at least " + std::to_string(lo), j);
  if (v > static_cast<double>(hi)) failGot(path, "must be at most " + std::to_string(hi), j);
  return static_cast<long long>(v);
}

std::string text(const json& j, const std::string& path) {
  if (!j.is_string()) failGot(path, "must be a string", j);
  return j.get<std::string>();
}

Vec3 vec3(const json& j, const std::string& path) {
  if (!j.is_array() || j.size() != 3) failGot(path, "must be an array of 3 numbers", j);
  Vec3 v;
  for (std::size_t a = 0; a < 3; ++a) v[static_cast<Eigen::Index>(a)] = number(j[a], item(path, a));
  return v;
}

// A 3x3 matrix as an array of three rows of three numbers.
Mat3 mat3(const json& j, const std::string& path) {
  if (!j.is_array() || j.size() != 3)
    failGot(path, "must be an array of 3 rows of 3 numbers", j);
  Mat3 m;
  for (std::size_t r = 0; r < 3; ++r) {
    const Vec3 row = vec3(j[r], item(path, r));
    m.row(static_cast<Eigen::Index>(r)) = row.transpose();
  }
  return m;
}

bool boolean(const json& j, const std::string& path) {
  if (!j.is_boolean()) failGot(path, "must be true or false", j);
  return j.get<bool>();
}

// A number in [lo, hi) or (lo, hi) or (lo, hi] as the flags say; `range` spells it for the
// message.
double inRange(const json& j, const std::string& path, double lo, bool loOpen, double hi,
               bool hiOpen, const std::string& range) {
  const double v = number(j, path);  // finite, so the comparisons below are safe
  const bool ok = (loOpen ? v > lo : v >= lo) && (hiOpen ? v < hi : v <= hi);
  if (!ok) failGot(path, "must lie in " + range, j);
  return v;
}

bool isInfinite(const json& j) {
  return j.is_null() || (j.is_string() && j.get<std::string>() == "infinite");
}

// Fracture toughness: a positive number of newtons, or "infinite"/null for unbreakable.
double toughness(const json& j, const std::string& path) {
  if (j.is_null() || (j.is_string() && j.get<std::string>() == "infinite"))
    return std::numeric_limits<double>::infinity();
  if (!j.is_number())
    failGot(path, "must be a positive number, newtons, or \"infinite\"/null (unbreakable)", j);
  return positive(j, path, "newtons (or \"infinite\"/null for unbreakable)");
}

// ---- Sections ----------------------------------------------------------------------------

Material preset(const std::string& name, const std::string& path) {
  const auto& names = materialPresetNames();
  for (const auto& n : names)
    if (n == name) return materialPreset(name);
  std::string list;
  for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
  fail(path, "unknown material preset '" + name + "' (known: " + list + ")");
}

// A preset name, or an object overriding a preset's constants. (E, nu) and (lambda, mu) are
// two parametrisations of the same two constants, so mixing them would be ambiguous.
Material parseMaterial(const json& j, const std::string& path) {
  if (j.is_string()) return preset(j.get<std::string>(), path);
  if (!j.is_object()) failGot(path, "must be a preset name or an object", j);
  checkKeys(j, path,
            {"base", "density", "youngs_modulus", "poisson_ratio", "lambda", "mu", "phi", "psi",
             "toughness", "toughness_tensor", "yield", "max_plastic", "creep", "violence",
             "brittleness", "model"});
  Material m = j.contains("base") ? preset(text(j["base"], join(path, "base")), join(path, "base"))
                                  : materialPreset("rubber");
  if (j.contains("density")) m.density = positive(j["density"], join(path, "density"), "kg/m^3");
  const bool hasE = j.contains("youngs_modulus"), hasNu = j.contains("poisson_ratio");
  const bool hasLambda = j.contains("lambda"), hasMu = j.contains("mu");
  if ((hasE || hasNu) && (hasLambda || hasMu))
    fail(join(path, hasLambda ? "lambda" : "mu"),
         "cannot be combined with youngs_modulus/poisson_ratio: give either (youngs_modulus, "
         "poisson_ratio) or (lambda, mu)");
  if (hasE || hasNu) {
    // The constant not given keeps the base preset's value.
    const double e = hasE ? positive(j["youngs_modulus"], join(path, "youngs_modulus"), "Pa")
                          : m.youngsModulus();
    double nu = m.poissonRatio();
    if (hasNu) {
      const std::string p = join(path, "poisson_ratio");
      nu = number(j["poisson_ratio"], p);
      if (!(nu > -1.0 && nu < 0.5)) failGot(p, "must lie in (-1, 0.5), dimensionless", j["poisson_ratio"]);
    }
    m.mu = e / (2.0 * (1.0 + nu));
    m.lambda = e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
  }
  if (hasLambda) m.lambda = number(j["lambda"], join(path, "lambda"));
  if (hasMu) m.mu = positive(j["mu"], join(path, "mu"), "Pa");
  if (j.contains("phi")) m.phi = nonNegative(j["phi"], join(path, "phi"), "Pa*s");
  if (j.contains("psi")) m.psi = nonNegative(j["psi"], join(path, "psi"), "Pa*s");
  // The tensor replaces the scalar (Material ignores `toughness` then), so giving both would
  // leave one silently unused.
  if (j.contains("toughness") && j.contains("toughness_tensor"))
    fail(join(path, "toughness"),
         "cannot be combined with toughness_tensor: give either a scalar toughness or a tensor");
  if (j.contains("toughness")) m.toughness = toughness(j["toughness"], join(path, "toughness"));
  if (j.contains("toughness_tensor")) {
    m.toughnessTensor = mat3(j["toughness_tensor"], join(path, "toughness_tensor"));
    m.anisotropicToughness = true;
  }
  // Plasticity (O'Brien et al. 2002). "infinite"/null: never yields, immediate flow.
  if (j.contains("yield")) {
    const std::string p = join(path, "yield");
    m.yield = isInfinite(j["yield"])
                  ? std::numeric_limits<double>::infinity()
                  : nonNegative(j["yield"], p, "dimensionless strain (or \"infinite\"/null: never yields)");
  }
  if (j.contains("max_plastic"))
    m.maxPlastic = inRange(j["max_plastic"], join(path, "max_plastic"), 0.0, false,
                           1.2247448713915890, true, "[0, sqrt(3/2) = 1.2247), dimensionless");
  if (j.contains("creep")) {
    const std::string p = join(path, "creep");
    m.creep = isInfinite(j["creep"]) ? std::numeric_limits<double>::infinity()
                                     : positive(j["creep"], p, "1/s (or \"infinite\"/null: immediate flow)");
  }
  if (j.contains("model")) {  // the element model
    const std::string p = join(path, "model"), name = text(j["model"], p);
    if (name == "stvk")
      m.model = ElementModel::StVenantKirchhoff;
    else if (name == "corotational")
      m.model = ElementModel::Corotational;
    else
      fail(p, "unknown element model '" + name + "' (known: stvk, corotational)");
  }
  validateMaterial(m, path);  // e.g. lambda + 2/3 mu > 0; tensor symmetric positive definite
  // The intuitive controls act on the constants above, so they come last. Brittleness sets
  // the elastic and plastic limits; giving those as well would leave one unused.
  if (j.contains("brittleness")) {
    const std::string p = join(path, "brittleness");
    if (j.contains("yield") || j.contains("max_plastic"))
      fail(p, std::string("cannot be combined with ") + (j.contains("yield") ? "yield" : "max_plastic") +
                  ": brittleness sets the elastic and plastic limits");
    m = applyBrittleness(m, inRange(j["brittleness"], p, 0.0, false, 1.0, false, "[0, 1]"), path);
  }
  if (j.contains("violence"))
    m = applyViolence(m, inRange(j["violence"], join(path, "violence"), 0.0, false, 1.0, false, "[0, 1]"),
                      path);
  if (m.model == ElementModel::Corotational) validateMaterial(m, path);  // brittleness may yield
  return m;
}

std::string resolvePath(const std::string& sceneDir, const std::string& p) {
  const fs::path file(p);
  if (file.is_absolute() || sceneDir.empty()) return file.lexically_normal().string();
  return (fs::path(sceneDir) / file).lexically_normal().string();
}

std::string existingFile(const json& j, const std::string& path, const std::string& sceneDir,
                         std::initializer_list<const char*> extensions) {
  const std::string given = text(j, path);
  if (given.empty()) fail(path, "must be a non-empty path");
  const std::string ext = fs::path(given).extension().string();
  bool ok = false;
  std::string list;
  for (const char* e : extensions) {
    ok = ok || ext == e;
    list += (list.empty() ? "" : ", ") + std::string(e);
  }
  if (!ok) fail(path, "unsupported file type '" + given + "' (expected " + list + ")");
  const std::string resolved = resolvePath(sceneDir, given);
  std::error_code ec;
  if (!fs::is_regular_file(resolved, ec)) fail(path, "file not found: " + resolved);
  return resolved;
}

MeshSource parseMesh(const json& j, const std::string& path, const std::string& sceneDir) {
  requireObject(j, path);
  checkKeys(j, path, {"box", "file", "geo", "surface", "size", "hollow", "scale"});
  const int kinds = int(j.contains("box")) + int(j.contains("file")) + int(j.contains("geo")) +
                    int(j.contains("surface"));
  if (kinds != 1)
    fail(path, "must give exactly one of box, file, geo, surface (got " + std::to_string(kinds) + ")");
  MeshSource m;
  if (j.contains("size") && !j.contains("geo") && !j.contains("surface"))
    fail(join(path, "size"), "only allowed with geo or surface (the box size goes in box.size)");
  for (const char* k : {"hollow", "scale"})
    if (j.contains(k) && !j.contains("surface")) fail(join(path, k), "only allowed with surface");
  if (j.contains("box")) {
    const std::string bp = join(path, "box");
    const json& b = j["box"];
    requireObject(b, bp);
    checkKeys(b, bp, {"size", "cells"});
    if (!b.contains("size")) fail(join(bp, "size"), "missing (required)");
    if (!b.contains("cells")) fail(join(bp, "cells"), "missing (required)");
    m.kind = MeshSource::Kind::Box;
    const std::string sp = join(bp, "size"), cp = join(bp, "cells");
    m.boxSize = vec3(b["size"], sp);
    if (!b["cells"].is_array() || b["cells"].size() != 3)
      failGot(cp, "must be an array of 3 integers", b["cells"]);
    for (std::size_t a = 0; a < 3; ++a) {
      const auto ai = static_cast<Eigen::Index>(a);
      if (!(m.boxSize[ai] > 0.0)) failGot(item(sp, a), "must be positive, metres", b["size"][a]);
      m.boxCells[a] = static_cast<int>(integer(b["cells"][a], item(cp, a), 1, 4096));
    }
    // Guard against a typo allocating gigabytes: 2e6 cells are 12e6 tets.
    const double total = double(m.boxCells[0]) * m.boxCells[1] * m.boxCells[2];
    if (total > 2e6) failGot(cp, "more than 2,000,000 cells in total", b["cells"]);
  } else if (j.contains("file")) {
    m.kind = MeshSource::Kind::File;
    m.path = existingFile(j["file"], join(path, "file"), sceneDir, {".msh", ".node", ".ele"});
  } else if (j.contains("surface")) {
    m.kind = MeshSource::Kind::Surface;
    if (!j.contains("size")) fail(join(path, "size"), "missing (required with surface), metres");
    m.geoSize = positive(j["size"], join(path, "size"), "metres");
    if (j.contains("hollow")) m.hollow = positive(j["hollow"], join(path, "hollow"), "metres");
    if (j.contains("scale")) m.surfaceScale = positive(j["scale"], join(path, "scale"), "a factor");
    const std::string sp = join(path, "surface");
    const std::string given = text(j["surface"], sp);
    if (given.rfind(kCgalPrefix, 0) == 0) {
      if (!isCgalSurfaceName(given))
        failGot(sp, "must be cgal:<path>.off, a file inside CGAL's data archive", j["surface"]);
      std::error_code ec;
      if (!fs::is_regular_file(cgalDataArchive(), ec))
        fail(sp, "'" + given + "' is in CGAL's example data, " + cgalDataArchive() +
                     ", which is missing: install Debian's libcgal-demo package (apt-get install "
                     "libcgal-demo, or scripts/install-deps.sh)");
      m.path = given;
    } else {
      m.path = existingFile(j["surface"], sp, sceneDir, {".off"});
    }
  } else {
    m.kind = MeshSource::Kind::Geo;
    if (!j.contains("size")) fail(join(path, "size"), "missing (required with geo), metres");
    m.geoSize = positive(j["size"], join(path, "size"), "metres");
    m.path = existingFile(j["geo"], join(path, "geo"), sceneDir, {".geo"});
  }
  return m;
}

NodeConstraintDef parseConstraint(const json& j, const std::string& path) {
  requireObject(j, path);
  checkKeys(j, path, {"region", "velocity", "start", "end"});
  NodeConstraintDef c;
  const std::string rp = join(path, "region");
  if (!j.contains("region")) fail(rp, "missing (required)");
  const json& r = j["region"];
  requireObject(r, rp);
  checkKeys(r, rp, {"min", "max"});
  if (!r.contains("min")) fail(join(rp, "min"), "missing (required)");
  if (!r.contains("max")) fail(join(rp, "max"), "missing (required)");
  c.regionMin = vec3(r["min"], join(rp, "min"));
  c.regionMax = vec3(r["max"], join(rp, "max"));
  for (int a = 0; a < 3; ++a)
    if (!(c.regionMin[a] <= c.regionMax[a]))
      fail(item(join(rp, "min"), static_cast<std::size_t>(a)),
           "must not exceed region.max[" + std::to_string(a) + "]");
  if (j.contains("velocity")) c.velocity = vec3(j["velocity"], join(path, "velocity"));
  if (j.contains("start")) c.start = number(j["start"], join(path, "start"));
  if (j.contains("end") && !j["end"].is_null()) {
    c.end = number(j["end"], join(path, "end"));
    if (!(c.end >= c.start)) failGot(join(path, "end"), "must not be before start", j["end"]);
  }
  return c;
}

// `false`/`true`, or an object overriding FractureDef's defaults field by field.
FractureDef parseFracture(const json& j, const std::string& path) {
  FractureDef f;
  if (j.is_boolean()) {
    f.enabled = j.get<bool>();
    return f;
  }
  if (!j.is_object()) failGot(path, "must be true, false or an object", j);
  checkKeys(j, path,
            {"enabled", "max_splits_per_step", "max_crack_tip_rounds", "snap_distance",
             "snap_edge", "quality_floor", "size_floor", "candidate_margin"});
  constexpr long long kMaxInt = std::numeric_limits<int>::max();
  if (j.contains("enabled")) f.enabled = boolean(j["enabled"], join(path, "enabled"));
  if (j.contains("max_splits_per_step"))
    f.maxSplitsPerStep = static_cast<int>(
        integer(j["max_splits_per_step"], join(path, "max_splits_per_step"), 1, kMaxInt));
  if (j.contains("max_crack_tip_rounds"))
    f.maxCrackTipRounds = static_cast<int>(
        integer(j["max_crack_tip_rounds"], join(path, "max_crack_tip_rounds"), 0, kMaxInt));
  if (j.contains("snap_distance"))
    f.snapDistance = inRange(j["snap_distance"], join(path, "snap_distance"), 0.0, false, 0.5,
                             true, "[0, 0.5), a fraction");
  if (j.contains("snap_edge"))
    f.snapEdge = inRange(j["snap_edge"], join(path, "snap_edge"), 0.0, false, 0.5, true,
                         "[0, 0.5), a fraction of the edge");
  if (j.contains("quality_floor"))
    f.qualityFloor = inRange(j["quality_floor"], join(path, "quality_floor"), 0.0, true, 1.0,
                             true, "(0, 1)");
  if (j.contains("size_floor"))
    f.sizeFloor = inRange(j["size_floor"], join(path, "size_floor"), 0.0, true, 1.0, true,
                          "(0, 1), a fraction of the original mesh's thinnest element");
  if (j.contains("candidate_margin"))
    f.candidateMargin = inRange(j["candidate_margin"], join(path, "candidate_margin"), 0.0, true,
                                1.0, false, "(0, 1]");
  return f;
}

// "sleep": false, true, or {"enabled", "speed", "rms_speed", "time"}.
SleepDef parseSleep(const json& j, const std::string& path) {
  SleepDef d;
  if (j.is_boolean()) {
    d.enabled = j.get<bool>();
    return d;
  }
  if (!j.is_object()) failGot(path, "must be true, false or an object", j);
  checkKeys(j, path, {"enabled", "speed", "rms_speed", "time"});
  if (j.contains("enabled")) d.enabled = boolean(j["enabled"], join(path, "enabled"));
  if (j.contains("speed")) d.speed = positive(j["speed"], join(path, "speed"), "m/s");
  if (j.contains("rms_speed")) d.rmsSpeed = nonNegative(j["rms_speed"], join(path, "rms_speed"), "m/s");
  if (j.contains("time")) d.time = positive(j["time"], join(path, "time"), "seconds");
  return d;
}

SceneBody parseBody(const json& j, const std::string& path, std::size_t i,
                    const std::string& sceneDir) {
  requireObject(j, path);
  checkKeys(j, path,
            {"name", "mesh", "material", "position", "rotation_deg", "velocity",
             "angular_velocity", "constraints", "fracture", "friction", "restitution",
             "self_contact", "damping", "sleep"});
  SceneBody b;
  b.def = defaultBodyDef();
  b.def.name = "body" + std::to_string(i);
  if (j.contains("name")) {
    b.def.name = text(j["name"], join(path, "name"));
    if (!isSafeName(b.def.name))
      failGot(join(path, "name"),
              "must be 1 to 64 letters, digits, '_' or '-' (it is used in file names)", j["name"]);
  }
  if (!j.contains("mesh")) fail(join(path, "mesh"), "missing (required)");
  b.mesh = parseMesh(j["mesh"], join(path, "mesh"), sceneDir);
  b.def.material = j.contains("material") ? parseMaterial(j["material"], join(path, "material"))
                                          : materialPreset("rubber");
  if (j.contains("position")) b.def.position = vec3(j["position"], join(path, "position"));
  if (j.contains("rotation_deg"))
    b.def.rotation = rotationFromEulerDegrees(vec3(j["rotation_deg"], join(path, "rotation_deg")));
  if (j.contains("velocity")) b.def.velocity = vec3(j["velocity"], join(path, "velocity"));
  if (j.contains("angular_velocity"))
    b.def.angularVelocity = vec3(j["angular_velocity"], join(path, "angular_velocity"));
  if (j.contains("constraints")) {
    const std::string cp = join(path, "constraints");
    if (!j["constraints"].is_array()) failGot(cp, "must be an array", j["constraints"]);
    for (std::size_t k = 0; k < j["constraints"].size(); ++k)
      b.def.constraints.push_back(parseConstraint(j["constraints"][k], item(cp, k)));
  }
  if (j.contains("fracture")) b.def.fracture = parseFracture(j["fracture"], join(path, "fracture"));
  if (j.contains("self_contact"))
    b.def.selfContact = boolean(j["self_contact"], join(path, "self_contact"));
  if (j.contains("damping")) b.def.damping = boolean(j["damping"], join(path, "damping"));
  if (j.contains("sleep")) b.def.sleep = parseSleep(j["sleep"], join(path, "sleep"));
  if (j.contains("friction"))
    b.friction = nonNegative(j["friction"], join(path, "friction"), "dimensionless");
  if (j.contains("restitution"))
    b.restitution = inRange(j["restitution"], join(path, "restitution"), 0.0, false, 1.0, false,
                            "[0, 1]");
  return b;
}

RigidShapeDef parseRigidShape(const json& j, const std::string& path, const std::string& sceneDir) {
  requireObject(j, path);
  checkKeys(j, path, {"sphere", "box", "capsule", "cylinder", "convex_hull", "mesh"});
  if (j.size() != 1)
    fail(path, "must give exactly one of sphere, box, capsule, cylinder, convex_hull, mesh (got " +
                   std::to_string(j.size()) + ")");
  RigidShapeDef sh;
  const std::string kind = j.begin().key();
  const std::string kp = join(path, kind);
  const json& k = j.begin().value();
  requireObject(k, kp);
  auto required = [&](const char* key) -> const json& {
    if (!k.contains(key)) fail(join(kp, key), "missing (required)");
    return k[key];
  };
  if (kind == "sphere") {
    checkKeys(k, kp, {"radius"});
    sh.kind = RigidShapeDef::Kind::Sphere;
    sh.radius = positive(required("radius"), join(kp, "radius"), "metres");
  } else if (kind == "box") {
    checkKeys(k, kp, {"half_extents"});
    sh.kind = RigidShapeDef::Kind::Box;
    const std::string hp = join(kp, "half_extents");
    sh.halfExtents = vec3(required("half_extents"), hp);
    for (std::size_t a = 0; a < 3; ++a)
      if (!(sh.halfExtents[static_cast<Eigen::Index>(a)] > 0.0))
        failGot(item(hp, a), "must be positive, metres", k["half_extents"][a]);
  } else if (kind == "capsule" || kind == "cylinder") {
    checkKeys(k, kp, {"radius", "half_height"});
    sh.kind = kind == "capsule" ? RigidShapeDef::Kind::Capsule : RigidShapeDef::Kind::Cylinder;
    sh.radius = positive(required("radius"), join(kp, "radius"), "metres");
    sh.halfHeight = positive(required("half_height"), join(kp, "half_height"), "metres");
  } else if (kind == "convex_hull") {
    checkKeys(k, kp, {"points"});
    sh.kind = RigidShapeDef::Kind::ConvexHull;
    const std::string pp = join(kp, "points");
    const json& pts = required("points");
    if (!pts.is_array() || pts.size() < 4)
      failGot(pp, "must be an array of at least 4 points [x, y, z]", pts);
    if (pts.size() > 100000) fail(pp, "more than 100,000 points");
    for (std::size_t i = 0; i < pts.size(); ++i) sh.points.push_back(vec3(pts[i], item(pp, i)));
    // A hull needs volume: some point must lie off the plane of three others.
    const Vec3 o = sh.points[0];
    double extent = 0.0, volume = 0.0;
    for (const Vec3& q : sh.points) extent = std::max(extent, (q - o).norm());
    for (std::size_t a = 1; a < sh.points.size() && volume == 0.0; ++a)
      for (std::size_t b = a + 1; b < sh.points.size() && volume == 0.0; ++b) {
        const Vec3 n = (sh.points[a] - o).cross(sh.points[b] - o);
        if (!(n.norm() > 1e-9 * extent * extent)) continue;
        for (std::size_t c = b + 1; c < sh.points.size(); ++c)
          if (std::abs(n.dot(sh.points[c] - o)) > 1e-9 * extent * extent * extent) {
            volume = 1.0;
            break;
          }
      }
    if (volume == 0.0) fail(pp, "the points are coplanar: a convex hull needs volume");
  } else {
    checkKeys(k, kp, {"file"});
    sh.kind = RigidShapeDef::Kind::Mesh;
    sh.path = existingFile(required("file"), join(kp, "file"), sceneDir, {".obj"});
  }
  return sh;
}

// The index of the rigid body named by j (a string), failing with the names there are.
int rigidBodyIndex(const json& j, const std::string& path, const std::vector<RigidBodyDef>& rigid) {
  const std::string name = text(j, path);
  for (std::size_t k = 0; k < rigid.size(); ++k)
    if (rigid[k].name == name) return static_cast<int>(k);
  std::string names;
  for (const RigidBodyDef& r : rigid) names += (names.empty() ? "" : ", ") + r.name;
  fail(path, "no rigid body is named '" + name + "' (rigid_bodies: " + names + ")");
}

JointDef parseJoint(const json& j, const std::string& path, const std::vector<RigidBodyDef>& rigid) {
  requireObject(j, path);
  checkKeys(j, path, {"type", "body", "other", "pivot", "axis"});
  JointDef d;
  const std::string tp = join(path, "type");
  if (!j.contains("type")) fail(tp, "missing (required: \"point\" or \"hinge\")");
  const std::string type = text(j["type"], tp);
  if (type == "point") d.type = JointDef::Type::Point;
  else if (type == "hinge") d.type = JointDef::Type::Hinge;
  else failGot(tp, "must be \"point\" or \"hinge\"", j["type"]);
  if (!j.contains("body")) fail(join(path, "body"), "missing (required: a rigid body's name)");
  d.body = rigidBodyIndex(j["body"], join(path, "body"), rigid);
  if (!(rigid[static_cast<std::size_t>(d.body)].mass > 0.0))
    fail(join(path, "body"), "must be a dynamic rigid body (mass > 0); '" +
                                 rigid[static_cast<std::size_t>(d.body)].name + "' is static");
  if (j.contains("other") && !j["other"].is_null()) {
    d.other = rigidBodyIndex(j["other"], join(path, "other"), rigid);
    if (d.other == d.body) fail(join(path, "other"), "must differ from body");
  }
  if (!j.contains("pivot")) fail(join(path, "pivot"), "missing (required), metres");
  d.pivot = vec3(j["pivot"], join(path, "pivot"));
  if (d.type == JointDef::Type::Hinge) {
    if (!j.contains("axis")) fail(join(path, "axis"), "missing (required for a hinge)");
    const Vec3 a = vec3(j["axis"], join(path, "axis"));
    if (!(a.norm() > 0.0)) fail(join(path, "axis"), "must not be zero");
    d.axis = a.normalized();
  } else if (j.contains("axis")) {
    fail(join(path, "axis"), "only for a hinge");
  }
  return d;
}

RigidBodyDef parseRigidBody(const json& j, const std::string& path, std::size_t i,
                            const std::string& sceneDir) {
  requireObject(j, path);
  checkKeys(j, path,
            {"name", "shape", "mass", "position", "rotation_deg", "velocity", "angular_velocity",
             "friction", "restitution"});
  RigidBodyDef r;
  r.name = "rigid" + std::to_string(i);
  if (j.contains("name")) {
    r.name = text(j["name"], join(path, "name"));
    if (!isSafeName(r.name))
      failGot(join(path, "name"),
              "must be 1 to 64 letters, digits, '_' or '-' (it is used in file names)", j["name"]);
  }
  if (!j.contains("shape")) fail(join(path, "shape"), "missing (required)");
  r.shape = parseRigidShape(j["shape"], join(path, "shape"), sceneDir);
  if (j.contains("mass")) r.mass = nonNegative(j["mass"], join(path, "mass"), "kg (0 = static)");
  if (r.shape.kind == RigidShapeDef::Kind::Mesh && r.mass != 0.0) {
    const std::string rule = "must be 0: a triangle mesh can only be static";
    if (!j.contains("mass")) {
      std::ostringstream d;
      d << rule << " (it is missing, and the default is " << r.mass << " kg)";
      fail(join(path, "mass"), d.str());
    }
    failGot(join(path, "mass"), rule, j["mass"]);
  }
  if (j.contains("position")) r.position = vec3(j["position"], join(path, "position"));
  if (j.contains("rotation_deg"))
    r.rotation = rotationFromEulerDegrees(vec3(j["rotation_deg"], join(path, "rotation_deg")));
  if (j.contains("velocity")) r.velocity = vec3(j["velocity"], join(path, "velocity"));
  if (j.contains("angular_velocity"))
    r.angularVelocity = vec3(j["angular_velocity"], join(path, "angular_velocity"));
  if (r.mass == 0.0 && (r.velocity.squaredNorm() > 0.0 || r.angularVelocity.squaredNorm() > 0.0))
    fail(join(path, j.contains("velocity") && r.velocity.squaredNorm() > 0.0 ? "velocity"
                                                                               : "angular_velocity"),
         "must be zero for a static body (mass 0)");
  if (j.contains("friction"))
    r.friction = nonNegative(j["friction"], join(path, "friction"), "dimensionless");
  if (j.contains("restitution"))
    r.restitution = inRange(j["restitution"], join(path, "restitution"), 0.0, false, 1.0, false,
                            "[0, 1]");
  return r;
}

ShardSettings parseShards(const json& j) {
  const std::string path = "bullet.shards";
  requireObject(j, path);
  checkKeys(j, path,
            {"enabled", "max_tets", "settle_energy", "settle_time", "convexity", "tets_per_part",
             "collision_margin", "linear_damping", "angular_damping", "linear_sleeping_threshold",
             "angular_sleeping_threshold", "sleep_speed", "sleep_time"});
  ShardSettings s;
  const auto key = [&](const char* k) { return join(path, k); };
  if (j.contains("enabled")) s.enabled = boolean(j["enabled"], key("enabled"));
  if (j.contains("max_tets")) s.maxTets = static_cast<int>(integer(j["max_tets"], key("max_tets"), 0, 1000000000));
  if (j.contains("settle_energy")) s.settleEnergy = nonNegative(j["settle_energy"], key("settle_energy"), "J/kg");
  if (j.contains("settle_time")) s.settleTime = nonNegative(j["settle_time"], key("settle_time"), "seconds");
  if (j.contains("convexity")) s.convexity = inRange(j["convexity"], key("convexity"), 0.0, true, 1.0, false, "(0, 1]");
  if (j.contains("tets_per_part"))
    s.tetsPerPart = static_cast<int>(integer(j["tets_per_part"], key("tets_per_part"), 1, 1000000));
  if (j.contains("collision_margin"))
    s.collisionMargin = nonNegative(j["collision_margin"], key("collision_margin"), "metres");
  if (j.contains("linear_damping"))
    s.linearDamping = inRange(j["linear_damping"], key("linear_damping"), 0.0, false, 1.0, false, "[0, 1]");
  if (j.contains("angular_damping"))
    s.angularDamping = inRange(j["angular_damping"], key("angular_damping"), 0.0, false, 1.0, false, "[0, 1]");
  if (j.contains("linear_sleeping_threshold"))
    s.linearSleepingThreshold = nonNegative(j["linear_sleeping_threshold"], key("linear_sleeping_threshold"), "m/s");
  if (j.contains("angular_sleeping_threshold"))
    s.angularSleepingThreshold = nonNegative(j["angular_sleeping_threshold"], key("angular_sleeping_threshold"), "rad/s");
  if (j.contains("sleep_speed")) s.sleepSpeed = nonNegative(j["sleep_speed"], key("sleep_speed"), "m/s");
  if (j.contains("sleep_time")) s.sleepTime = positive(j["sleep_time"], key("sleep_time"), "seconds");
  return s;
}

CouplingSettings parseCoupling(const json& j) {
  const std::string path = "bullet.contact";
  requireObject(j, path);
  checkKeys(j, path,
            {"stiffness", "kinetic_ratio", "margin", "look_ahead", "speculative", "max_push_velocity", "support_damping"});
  CouplingSettings c;
  const auto key = [&](const char* k) { return join(path, k); };
  if (j.contains("stiffness")) c.stiffness = inRange(j["stiffness"], key("stiffness"), 0.0, true, 0.25, false, "(0, 0.25]");
  if (j.contains("kinetic_ratio"))
    c.kineticRatio = inRange(j["kinetic_ratio"], key("kinetic_ratio"), 0.0, true, 1.0, false, "(0, 1]");
  if (j.contains("margin")) c.margin = nonNegative(j["margin"], key("margin"), "metres");
  if (j.contains("look_ahead")) c.lookAhead = boolean(j["look_ahead"], key("look_ahead"));
  if (j.contains("speculative")) c.speculative = boolean(j["speculative"], key("speculative"));
  if (j.contains("max_push_velocity"))
    c.maxPushVelocity = positive(j["max_push_velocity"], key("max_push_velocity"), "m/s");
  if (j.contains("support_damping"))
    c.supportDamping = nonNegative(j["support_damping"], key("support_damping"), "dimensionless");
  return c;
}

RestingSettings parseResting(const json& j) {
  const std::string path = "bullet.resting";
  requireObject(j, path);
  checkKeys(j, path, {"enabled", "rolling_friction"});
  RestingSettings r;
  const auto key = [&](const char* k) { return join(path, k); };
  if (j.contains("enabled")) r.enabled = boolean(j["enabled"], key("enabled"));
  if (j.contains("rolling_friction"))
    r.rollingFriction = nonNegative(j["rolling_friction"], key("rolling_friction"), "metres");
  return r;
}

// bullet: {substep, shards, contact, resting, multipoint_planes, multipoint_convex}.
void parseBullet(const json& j, SceneDef& s) {
  requireObject(j, "bullet");
  checkKeys(j, "bullet", {"substep", "shards", "contact", "resting", "multipoint_planes", "multipoint_convex"});
  if (j.contains("contact")) s.coupling = parseCoupling(j["contact"]);
  if (j.contains("resting")) s.resting = parseResting(j["resting"]);
  if (j.contains("multipoint_planes")) s.multipointPlanes = boolean(j["multipoint_planes"], "bullet.multipoint_planes");
  if (j.contains("multipoint_convex")) s.multipointConvex = boolean(j["multipoint_convex"], "bullet.multipoint_convex");
  if (j.contains("substep")) {
    s.bulletSubstep = positive(j["substep"], "bullet.substep", "seconds");
    if (s.bulletSubstep > 0.1) failGot("bullet.substep", "must be at most 0.1 s", j["substep"]);
  }
  if (j.contains("shards")) s.shards = parseShards(j["shards"]);
}

IntegratorDef parseIntegrator(const json& j) {
  const std::string path = "integrator";
  requireObject(j, path);
  checkKeys(j, path,
            {"type", "dt", "safety", "scheme", "max_substeps", "allow_unstable_dt", "implicit_dt",
             "newton_iterations", "cg_tolerance", "cg_max_iterations", "coarse_reuse", "stiffness_reuse",
             "error_tolerance"});
  IntegratorDef in;
  if (j.contains("type")) {
    const std::string t = text(j["type"], "integrator.type");
    if (t == "implicit") {
      in.type = IntegratorType::Implicit;
    } else if (t != "explicit") {
      fail("integrator.type", "unknown type '" + t + "' (known: explicit, implicit)");
    }
  }
  if (j.contains("dt") && !j["dt"].is_null()) {
    in.fixedDt = positive(j["dt"], "integrator.dt", "seconds (or null for automatic)");
    if (in.type == IntegratorType::Implicit)
      fail("integrator.dt", "is the explicit fixed substep; with \"implicit\" use implicit_dt");
  }
  if (j.contains("allow_unstable_dt"))
    in.allowUnstableDt = boolean(j["allow_unstable_dt"], "integrator.allow_unstable_dt");
  if (j.contains("safety")) {
    in.safety = number(j["safety"], "integrator.safety");
    if (!(in.safety > 0.0 && in.safety <= 1.0))
      failGot("integrator.safety", "must lie in (0, 1]", j["safety"]);
  }
  if (j.contains("scheme")) {
    const std::string s = text(j["scheme"], "integrator.scheme");
    if (s == "symplectic_euler") {
      in.scheme = ExplicitScheme::SymplecticEuler;
    } else if (s == "velocity_verlet") {
      in.scheme = ExplicitScheme::VelocityVerlet;
    } else {
      fail("integrator.scheme",
           "unknown scheme '" + s + "' (known: symplectic_euler, velocity_verlet)");
    }
  }
  if (j.contains("max_substeps"))
    in.maxSubstepsPerStep = static_cast<long>(
        integer(j["max_substeps"], "integrator.max_substeps", 1, 1'000'000'000'000LL));
  if (j.contains("implicit_dt"))
    in.implicitDt = positive(j["implicit_dt"], "integrator.implicit_dt", "seconds");
  if (j.contains("newton_iterations"))
    in.newtonIterations =
        static_cast<int>(integer(j["newton_iterations"], "integrator.newton_iterations", 1, 1000));
  if (j.contains("cg_tolerance")) {
    in.cgTolerance = number(j["cg_tolerance"], "integrator.cg_tolerance");
    if (!(in.cgTolerance > 0.0 && in.cgTolerance < 1.0))
      failGot("integrator.cg_tolerance", "must lie in (0, 1)", j["cg_tolerance"]);
  }
  if (j.contains("cg_max_iterations"))
    in.cgMaxIterations = static_cast<int>(
        integer(j["cg_max_iterations"], "integrator.cg_max_iterations", 1, 100'000'000));
  if (j.contains("coarse_reuse"))
    in.coarseReuse = static_cast<int>(integer(j["coarse_reuse"], "integrator.coarse_reuse", 1, 1'000'000));
  if (j.contains("stiffness_reuse")) {
    in.stiffnessReuse = number(j["stiffness_reuse"], "integrator.stiffness_reuse");
    if (!(in.stiffnessReuse >= 0.0 && in.stiffnessReuse <= 0.1))
      failGot("integrator.stiffness_reuse", "must lie in [0, 0.1]", j["stiffness_reuse"]);
  }
  if (j.contains("error_tolerance")) {
    in.errorTolerance = nonNegative(j["error_tolerance"], "integrator.error_tolerance", "m/s (0: off)");
    if (in.errorTolerance > 0.0 && in.type == IntegratorType::Implicit)
      fail("integrator.error_tolerance", "is the explicit substeps' error control; not with \"implicit\"");
    if (in.errorTolerance > 0.0 && in.fixedDt > 0.0)
      fail("integrator.error_tolerance", "needs automatic substeps (integrator.dt null), not a fixed one");
  }
  return in;
}

GroundDef parseGround(const json& j) {
  const std::string path = "ground";
  requireObject(j, path);
  checkKeys(j, path, {"height", "friction", "stiffness", "damping_ratio", "normal"});
  GroundDef g;
  g.enabled = true;
  if (j.contains("height")) g.height = number(j["height"], "ground.height");
  if (j.contains("friction")) g.friction = nonNegative(j["friction"], "ground.friction", "dimensionless");
  if (j.contains("stiffness")) g.stiffness = positive(j["stiffness"], "ground.stiffness", "1/s^2");
  if (j.contains("damping_ratio")) {
    g.dampingRatio = number(j["damping_ratio"], "ground.damping_ratio");
    if (!(g.dampingRatio >= 0.0 && g.dampingRatio <= 1.0))
      failGot("ground.damping_ratio", "must lie in [0, 1]", j["damping_ratio"]);
  }
  if (j.contains("normal")) {
    g.normal = vec3(j["normal"], "ground.normal");
    if (!(g.normal.norm() > 1e-12)) failGot("ground.normal", "must be a non-zero vector", j["normal"]);
    g.normal.normalize();
  }
  return g;
}

FemContactDef parseContact(const json& j) {
  const std::string path = "contact";
  requireObject(j, path);
  checkKeys(j, path, {"enabled", "stiffness", "damping_ratio", "friction"});
  FemContactDef c;
  if (j.contains("enabled")) c.enabled = boolean(j["enabled"], "contact.enabled");
  if (j.contains("stiffness"))
    c.stiffness = inRange(j["stiffness"], "contact.stiffness", 0.0, true, 1.0, false, "(0, 1]");
  if (j.contains("damping_ratio"))
    c.dampingRatio =
        inRange(j["damping_ratio"], "contact.damping_ratio", 0.0, false, 1.0, false, "[0, 1]");
  if (j.contains("friction"))
    c.friction = nonNegative(j["friction"], "contact.friction", "dimensionless");
  return c;
}

render::Camera parseCamera(const json& j) {
  const std::string path = "output.camera";
  requireObject(j, path);
  checkKeys(j, path, {"eye", "target", "up", "fov_deg"});
  for (const char* key : {"eye", "target"})
    if (!j.contains(key)) fail(join(path, key), "missing (required), 3 numbers, metres");
  render::Camera c;
  c.eye = vec3(j["eye"], path + ".eye");
  c.target = vec3(j["target"], path + ".target");
  if (j.contains("up")) c.up = vec3(j["up"], path + ".up");
  if (j.contains("fov_deg"))
    c.fovDeg = inRange(j["fov_deg"], path + ".fov_deg", 0.0, true, 180.0, true, "(0, 180) degrees");
  render::validateCamera(c, path);  // eye = target, up zero or along the view: names the key
  return c;
}

OutputDef parseOutput(const json& j) {
  requireObject(j, "output");
  checkKeys(j, "output",
            {"every_frames", "meshes", "images", "image_size", "camera", "contact_sheet_frames"});
  OutputDef o;
  if (j.contains("every_frames"))
    o.everyFrames = static_cast<int>(integer(j["every_frames"], "output.every_frames", 1, 1'000'000'000));
  if (j.contains("meshes")) {
    const json& m = j["meshes"];
    if (!m.is_array()) failGot("output.meshes", "must be an array of format names", m);
    o.obj = o.ply = o.vtu = false;
    for (std::size_t i = 0; i < m.size(); ++i) {
      const std::string p = item("output.meshes", i);
      const std::string f = text(m[i], p);
      if (f == "obj") {
        o.obj = true;
      } else if (f == "ply") {
        o.ply = true;
      } else if (f == "vtu") {
        o.vtu = true;
      } else {
        fail(p, "unknown mesh format '" + f + "' (known: obj, ply, vtu)");
      }
    }
  }
  if (j.contains("images")) o.images = boolean(j["images"], "output.images");
  if (j.contains("image_size")) {
    const json& size = j["image_size"];
    if (!size.is_array() || size.size() != 2)
      failGot("output.image_size", "must be an array of 2 integers [width, height], pixels", size);
    o.imageWidth = static_cast<int>(integer(size[0], "output.image_size[0]", 16, 4096));
    o.imageHeight = static_cast<int>(integer(size[1], "output.image_size[1]", 16, 4096));
  }
  if (j.contains("contact_sheet_frames"))
    o.contactSheetFrames =
        static_cast<int>(integer(j["contact_sheet_frames"], "output.contact_sheet_frames", 0, 32));
  if (j.contains("camera")) o.camera = parseCamera(j["camera"]);
  return o;
}

// nlohmann::json keeps the last of repeated keys; a scene with two "material" entries would
// silently lose one, so duplicates are rejected while parsing, with their path.
class DuplicateKeyCheck {
 public:
  bool operator()(int /*depth*/, json::parse_event_t event, json& parsed) {
    using E = json::parse_event_t;
    switch (event) {
      case E::object_start:
      case E::array_start:
        countElement();
        frames_.push_back({event == E::array_start, 0, {}, {}});
        break;
      case E::object_end:
      case E::array_end:
        if (!frames_.empty()) frames_.pop_back();
        break;
      case E::key:
        if (!frames_.empty()) {
          Frame& f = frames_.back();
          const std::string k = parsed.get<std::string>();
          if (!f.keys.insert(k).second) {
            std::string p;
            for (std::size_t i = 0; i + 1 < frames_.size(); ++i) p = segment(p, frames_[i]);
            fail(join(p, k), "duplicate key");
          }
          f.key = k;
        }
        break;
      case E::value:
        countElement();
        break;
    }
    return true;
  }

 private:
  struct Frame {
    bool array;
    std::size_t count;  // elements seen so far (arrays)
    std::string key;    // current key (objects)
    std::set<std::string> keys;
  };
  static std::string segment(const std::string& p, const Frame& f) {
    return f.array ? item(p, f.count - 1) : join(p, f.key);
  }
  void countElement() {
    if (!frames_.empty() && frames_.back().array) ++frames_.back().count;
  }
  std::vector<Frame> frames_;
};

}  // namespace

bool isSafeName(const std::string& name) {
  if (name.empty() || name.size() > 64) return false;
  for (const char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

int SceneDef::frameCount() const { return static_cast<int>(std::lround(duration * fps)); }

SceneDef parseScene(const std::string& jsonText, const std::string& sceneDir,
                    const std::string& source) {
  json root;
  try {
    root = json::parse(jsonText, DuplicateKeyCheck{}, /*allow_exceptions=*/true,
                       /*ignore_comments=*/true);
  } catch (const json::parse_error& e) {
    // what() is "[json.exception.parse_error.101] parse error at line L, column C: ...".
    std::string detail = e.what();
    const std::string marker = "parse error at ";
    const auto at = detail.find(marker);
    if (at != std::string::npos) detail = detail.substr(at + marker.size());
    throw Error(source + ": JSON parse error at byte " + std::to_string(e.byte) + ": " + detail);
  } catch (const json::exception& e) {
    // e.g. out_of_range 406 for a number too large for a double (1e400).
    std::string detail = e.what();
    const auto close = detail.find("] ");
    if (close != std::string::npos) detail = detail.substr(close + 2);
    throw Error(source + ": JSON error: " + detail);
  }
  requireObject(root, "");
  checkKeys(root, "",
            {"description", "duration", "fps", "gravity", "integrator", "ground", "bodies",
             "output", "guard_singular_value", "rigid_bodies", "bullet", "contact",
             "threads", "joints"});
  SceneDef s;
  s.sceneDir = sceneDir;
  if (root.contains("description")) text(root["description"], "description");
  if (root.contains("duration")) s.duration = positive(root["duration"], "duration", "seconds");
  if (root.contains("fps")) s.fps = static_cast<int>(integer(root["fps"], "fps", 1, 1'000'000));
  // Checked on the product before frameCount() rounds it to an int.
  if (s.duration * s.fps > 1e8) fail("duration", "more than 1e8 frames at this fps");
  if (s.frameCount() < 1)
    fail("duration", "shorter than half a frame (1/fps); no frame would be simulated");
  if (root.contains("gravity")) s.world.gravity = vec3(root["gravity"], "gravity");
  if (root.contains("integrator")) s.world.integrator = parseIntegrator(root["integrator"]);
  if (root.contains("ground")) s.world.ground = parseGround(root["ground"]);
  if (root.contains("contact")) s.world.contact = parseContact(root["contact"]);
  if (root.contains("guard_singular_value"))
    s.world.guardSingularValue = number(root["guard_singular_value"], "guard_singular_value");
  if (root.contains("output")) s.output = parseOutput(root["output"]);
  if (root.contains("threads"))
    s.world.threads = static_cast<int>(integer(root["threads"], "threads", 1, 1024));

  if (root.contains("rigid_bodies")) {
    const json& rigid = root["rigid_bodies"];
    if (!rigid.is_array()) failGot("rigid_bodies", "must be an array of rigid bodies", rigid);
    if (rigid.size() > 100000) fail("rigid_bodies", "more than 100,000 rigid bodies");
    for (std::size_t i = 0; i < rigid.size(); ++i)
      s.rigidBodies.push_back(parseRigidBody(rigid[i], item("rigid_bodies", i), i, sceneDir));
  }
  if (root.contains("bullet")) {
    if (s.rigidBodies.empty())
      fail("bullet", "only allowed with rigid_bodies (scenes without them are not run by Bullet)");
    parseBullet(root["bullet"], s);
  }
  const json noBodies = json::array();
  if (!root.contains("bodies") && s.rigidBodies.empty()) fail("bodies", "missing (required)");
  const json& bodies = root.contains("bodies") ? root["bodies"] : noBodies;
  if (!bodies.is_array()) failGot("bodies", "must be an array of bodies", bodies);
  if (bodies.empty() && s.rigidBodies.empty())
    fail("bodies", "must contain at least one body (or give rigid_bodies)");
  for (std::size_t i = 0; i < bodies.size(); ++i) {
    SceneBody b = parseBody(bodies[i], item("bodies", i), i, sceneDir);
    for (std::size_t k = 0; k < s.bodies.size(); ++k)
      if (s.bodies[k].def.name == b.def.name)
        fail(item("bodies", i) + ".name",
             "duplicate body name '" + b.def.name + "' (also bodies[" + std::to_string(k) +
                 "]; names must be unique since they name the output files)");
    s.bodies.push_back(std::move(b));
  }
  // Rigid body names share the namespace of body names (output files, summary).
  for (std::size_t i = 0; i < s.rigidBodies.size(); ++i) {
    const std::string& name = s.rigidBodies[i].name;
    for (std::size_t k = 0; k < s.bodies.size(); ++k)
      if (s.bodies[k].def.name == name)
        fail(item("rigid_bodies", i) + ".name",
             "duplicate name '" + name + "' (also bodies[" + std::to_string(k) + "])");
    for (std::size_t k = 0; k < i; ++k)
      if (s.rigidBodies[k].name == name)
        fail(item("rigid_bodies", i) + ".name",
             "duplicate name '" + name + "' (also rigid_bodies[" + std::to_string(k) + "])");
  }
  if (root.contains("joints")) {
    const json& joints = root["joints"];
    if (s.rigidBodies.empty()) fail("joints", "only allowed with rigid_bodies (they join rigid bodies)");
    if (!joints.is_array()) failGot("joints", "must be an array of joints", joints);
    for (std::size_t i = 0; i < joints.size(); ++i)
      s.joints.push_back(parseJoint(joints[i], item("joints", i), s.rigidBodies));
  }
  validateWorldDef(s.world);  // its messages name the keys too ("integrator.safety", ...)
  return s;
}

TriangleSoup readObjTriangles(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open OBJ file");
  TriangleSoup soup;
  std::string line;
  long lineNo = 0;
  auto bad = [&](const std::string& why) -> Error {
    return Error(path + ":" + std::to_string(lineNo) + ": " + why);
  };
  while (std::getline(in, line)) {
    ++lineNo;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::string tag;
    if (!(ls >> tag) || tag[0] == '#') continue;
    if (tag == "v") {
      Vec3 v;
      for (int a = 0; a < 3; ++a) {
        std::string tok;
        if (!(ls >> tok)) throw bad("vertex needs 3 coordinates");
        std::size_t used = 0;
        double x = 0.0;
        try {
          x = std::stod(tok, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used != tok.size() || !std::isfinite(x))
          throw bad("vertex coordinate '" + tok + "' is not a finite number");
        v[a] = x;
      }
      if (soup.vertices.size() >= 10'000'000) throw bad("more than 10,000,000 vertices");
      soup.vertices.push_back(v);
    } else if (tag == "f") {
      std::vector<int> face;
      std::string tok;
      while (ls >> tok) {
        const std::string index = tok.substr(0, tok.find('/'));
        std::size_t used = 0;
        long long k = 0;
        try {
          k = std::stoll(index, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (index.empty() || used != index.size())
          throw bad("face vertex '" + tok + "' is not an index");
        const long long n = static_cast<long long>(soup.vertices.size());
        const long long resolved = k > 0 ? k - 1 : n + k;  // negative: relative to the end
        if (k == 0 || resolved < 0 || resolved >= n)
          throw bad("face vertex index " + index + " out of range (" + std::to_string(n) +
                    " vertices so far)");
        face.push_back(static_cast<int>(resolved));
      }
      if (face.size() < 3) throw bad("face needs at least 3 vertices");
      for (std::size_t t = 1; t + 1 < face.size(); ++t)  // fan
        soup.triangles.push_back({face[0], face[t], face[t + 1]});
    }
    // vt, vn, g, o, s, usemtl, mtllib, l, ...: not needed for a collision mesh.
  }
  if (in.bad()) throw Error(path + ": cannot read OBJ file");
  if (soup.triangles.empty()) throw Error(path + ": no faces (f lines) in OBJ file");
  return soup;
}

SceneDef loadScene(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw Error(path + ": no such scene file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open scene file");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw Error(path + ": cannot read scene file");
  const std::string dir = fs::path(path).parent_path().string();
  try {
    return parseScene(text.str(), dir, path);
  } catch (const Error& e) {
    const std::string msg = e.what();
    if (msg.rfind(path + ":", 0) == 0) throw;  // already names the file (parse errors)
    throw Error(path + ": " + msg);
  }
}

}  // namespace bf::scene
