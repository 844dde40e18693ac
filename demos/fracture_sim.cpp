// fracture-sim: the headless runner. `info` describes a mesh file, `run` simulates a scene.
// Exit codes: 0 success, 1 bad input (bf::Error), 2 usage error, 3 the run produced a NaN.

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bullet_fracture/error.h"
#include "bullet_fracture/io/mesh_readers.h"
#include "bullet_fracture/tet_mesh.h"
#include "scene/run.h"
#include "scene/scene.h"

namespace {

namespace fs = std::filesystem;

constexpr const char* kUsage =
    "Usage:\n"
    "  fracture-sim run SCENE.json [--out DIR] [--quiet]\n"
    "      Simulate a scene (see demos/scene_format.md). Writes meshes, .pvd series and\n"
    "      summary.json into DIR (default out/<scene name>). --quiet: no progress line.\n"
    "  fracture-sim info MESH [--size H]\n"
    "      Print one JSON object describing a .msh, .node/.ele or .geo mesh (a .geo file is\n"
    "      meshed by gmsh with element size H metres, required for .geo).\n"
    "  fracture-sim --help\n"
    "Exit status: 0 success, 1 bad input, 2 usage error, 3 NaN during the run.\n";

// A command line that does not make sense: exit 2 with the usage hint.
class UsageError : public std::runtime_error {
 public:
  explicit UsageError(const std::string& m) : std::runtime_error(m) {}
};

double parseSize(const std::string& text) {
  std::size_t used = 0;
  double h = 0.0;
  try {
    h = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || !std::isfinite(h) || !(h > 0.0))
    throw UsageError("--size: expected a positive length in metres (got '" + text + "')");
  return h;
}

// A private temporary folder for gmsh, removed when the command ends.
class TempDir {
 public:
  TempDir()
      : path_((fs::temp_directory_path() / ("fracture-sim-" + std::to_string(getpid()))).string()) {
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

int info(const std::vector<std::string>& args) {
  std::string path;
  std::string size;
  for (std::size_t i = 0; i < args.size(); ++i) {
    if (args[i] == "--size") {
      if (i + 1 >= args.size()) throw UsageError("--size needs a value");
      size = args[++i];
    } else if (!args[i].empty() && args[i][0] == '-') {
      throw UsageError("info: unknown option '" + args[i] + "'");
    } else if (path.empty()) {
      path = args[i];
    } else {
      throw UsageError("info: only one mesh file is allowed");
    }
  }
  if (path.empty()) throw UsageError("info: missing MESH argument");
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw bf::Error(path + ": no such file");
  const bool geo = fs::path(path).extension() == ".geo";
  if (geo && size.empty()) throw UsageError("info: a .geo file needs --size H (metres)");
  if (!geo && !size.empty()) throw UsageError("info: --size applies to .geo files only");

  bf::TetMesh mesh;
  if (geo) {
    const TempDir tmp;
    mesh = bf::io::meshGeoWithGmsh(path, parseSize(size), tmp.path());
  } else {
    mesh = bf::io::readMeshFile(path);
  }
  const bf::MeshCheck check = bf::prepareMesh(mesh, path);
  const bf::MeshStats st = bf::meshStats(mesh);
  const nlohmann::json j = {{"file", path},
                            {"nodes", st.nodes},
                            {"tets", st.tets},
                            {"volume", st.volume},
                            {"surface_triangles", st.surfaceTriangles},
                            {"min_quality", st.minQuality},
                            {"reoriented", check.reoriented}};
  std::cout << j.dump(2) << '\n';
  return 0;
}

int run(const std::vector<std::string>& args) {
  std::string scenePath;
  std::string outDir;
  bool quiet = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    if (args[i] == "--out") {
      if (i + 1 >= args.size()) throw UsageError("--out needs a directory");
      outDir = args[++i];
    } else if (args[i] == "--quiet") {
      quiet = true;
    } else if (!args[i].empty() && args[i][0] == '-') {
      throw UsageError("run: unknown option '" + args[i] + "'");
    } else if (scenePath.empty()) {
      scenePath = args[i];
    } else {
      throw UsageError("run: only one scene file is allowed");
    }
  }
  if (scenePath.empty()) throw UsageError("run: missing SCENE.json argument");
  if (outDir.empty()) outDir = (fs::path("out") / fs::path(scenePath).stem()).string();

  const bf::scene::SceneDef scene = bf::scene::loadScene(scenePath);
  bf::scene::RunOptions opt;
  opt.progress = !quiet;
  const bf::scene::RunSummary s = bf::scene::runScene(scene, outDir, opt);
  if (s.nanDetected) {
    std::cerr << "fracture-sim: NaN detected at the end of frame " << s.nanFrame << " (t = "
              << s.simTime << " s); stopped. Summary in " << outDir << "/summary.json\n";
    return 3;
  }
  std::printf("%s: %d frames (%.3f s simulated, %lld substeps of %.3g s) in %.2f s wall; "
              "%d pieces, %ld fracture events; %d frames written to %s\n",
              scenePath.c_str(), s.framesDone, s.simTime, static_cast<long long>(s.steps),
              s.substep, s.wallTime, s.piecesFinal, s.fractureEvents, s.framesWritten,
              outDir.c_str());
  return 0;
}

int dispatch(const std::vector<std::string>& args) {
  if (args.empty()) throw UsageError("missing command");
  const std::string& cmd = args[0];
  if (cmd == "--help" || cmd == "-h" || cmd == "help") {
    std::cout << kUsage;
    return 0;
  }
  const std::vector<std::string> rest(args.begin() + 1, args.end());
  for (const std::string& a : rest)
    if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      return 0;
    }
  if (cmd == "info") return info(rest);
  if (cmd == "run") return run(rest);
  throw UsageError("unknown command '" + cmd + "'");
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return dispatch(std::vector<std::string>(argv + 1, argv + argc));
  } catch (const UsageError& e) {
    std::cerr << "fracture-sim: " << e.what() << "\nTry 'fracture-sim --help'.\n";
    return 2;
  } catch (const bf::Error& e) {
    std::cerr << "fracture-sim: " << e.what() << '\n';
    return 1;
  } catch (const std::exception& e) {
    // Not bad input as such (out of memory, a filesystem failure): still a clean exit.
    std::cerr << "fracture-sim: error: " << e.what() << '\n';
    return 1;
  }
}
