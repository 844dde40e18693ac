// fracture-sim: the headless runner. `info` describes a mesh file, `run` simulates a scene.
// `calibrate` runs the standard drop over the intuitive controls. Exit codes: 0 success,
// 1 bad input (bf::Error), 2 usage error, 3 the run produced a NaN, 4 calibration not
// monotone in violence.

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bullet_fracture/error.h"
#include "bullet_fracture/io/mesh_readers.h"
#include "bullet_fracture/tet_mesh.h"
#include "scene/calibrate.h"
#include "scene/run.h"
#include "scene/scene.h"
#include "study/study_command.h"

namespace {

namespace fs = std::filesystem;

constexpr const char* kUsage =
    "Usage:\n"
    "  fracture-sim run SCENE.json [--out DIR] [--quiet] [--no-images] [--threads N]\n"
    "                  [--mesh-cache DIR]\n"
    "      Simulate a scene (see demos/scene_format.md). Writes meshes, .pvd series, PNG\n"
    "      frames (DIR/frames/), DIR/contact_sheet.png and summary.json into DIR (default\n"
    "      out/<scene name>). --quiet: no progress line. --no-images: no PNG files.\n"
    "      --threads N: element loops on N threads (overrides the scene's threads; the\n"
    "      result is bit-identical for every N). --mesh-cache DIR: where meshes made by\n"
    "      gmsh from .geo files are kept for the next run (default <build>/mesh_cache).\n"
    "  fracture-sim info MESH [--size H]\n"
    "      Print one JSON object describing a .msh, .node/.ele or .geo mesh (a .geo file is\n"
    "      meshed by gmsh with element size H metres, required for .geo).\n"
    "  fracture-sim calibrate [--out DIR] [--quick]\n"
    "      Run the standard drop over violence 0..1 and brittleness 0..1 and write\n"
    "      DIR/calibration.csv and DIR/standard_drop.json (default DIR out/calibration).\n"
    "      --quick: five violence and three brittleness values instead of nine and five.\n"
    "  fracture-sim study --out DIR [--quick] [--figures] [--vs-bullet]\n"
    "      The speed/accuracy study: reference problems over integrator x time step x mesh,\n"
    "      this project's integrators and Bullet's own FEM. Writes DIR/trade.csv,\n"
    "      DIR/trade.png (needs python3-matplotlib), DIR/bullet_settings.json; --figures also\n"
    "      DIR/figures.json. --quick: the subset that runs in under two minutes.\n"
    "      --vs-bullet: only the cantilever against Bullet's FEM at about 1k, 10k and 50k\n"
    "      tets (time per step and tip error), into DIR/vs_bullet.json.\n"
    "  fracture-sim --help\n"
    "Exit status: 0 success, 1 bad input, 2 usage error, 3 NaN during the run,\n"
    "4 calibration not monotone in violence.\n";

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
  bool images = true;
  int threads = 0;  // 0: as the scene says
  std::string meshCache = bf::scene::defaultMeshCacheDir();
  for (std::size_t i = 0; i < args.size(); ++i) {
    if (args[i] == "--mesh-cache") {
      if (i + 1 >= args.size()) throw UsageError("--mesh-cache needs a directory");
      meshCache = args[++i];
    } else if (args[i] == "--out") {
      if (i + 1 >= args.size()) throw UsageError("--out needs a directory");
      outDir = args[++i];
    } else if (args[i] == "--threads") {
      if (i + 1 >= args.size()) throw UsageError("--threads needs a count");
      const std::string& text = args[++i];
      char* end = nullptr;
      const long n = std::strtol(text.c_str(), &end, 10);
      if (text.empty() || *end != '\0' || n < 1 || n > 1024)
        throw UsageError("--threads: expected a whole number from 1 to 1024 (got '" + text + "')");
      threads = static_cast<int>(n);
    } else if (args[i] == "--quiet") {
      quiet = true;
    } else if (args[i] == "--no-images") {
      images = false;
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

  bf::scene::SceneDef scene = bf::scene::loadScene(scenePath);
  if (threads > 0) scene.world.threads = threads;
  bf::scene::RunOptions opt;
  opt.progress = !quiet;
  opt.images = images;
  opt.meshCache = meshCache;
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

int calibrate(const std::vector<std::string>& args) {
  std::string outDir = (fs::path("out") / "calibration").string();
  bool quick = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    if (args[i] == "--out") {
      if (i + 1 >= args.size()) throw UsageError("--out needs a directory");
      outDir = args[++i];
    } else if (args[i] == "--quick") {
      quick = true;
    } else {
      throw UsageError("calibrate: unknown argument '" + args[i] + "'");
    }
  }
  std::error_code ec;
  fs::create_directories(outDir, ec);
  if (ec) throw bf::Error(outDir + ": cannot create directory: " + ec.message());
  const std::vector<double> violence =
      quick ? std::vector<double>{0, 0.25, 0.5, 0.75, 1}
            : std::vector<double>{0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1};
  const std::vector<double> brittleness =
      quick ? std::vector<double>{0, 0.5, 1} : std::vector<double>{0, 0.25, 0.5, 0.75, 1};
  // Violence at brittleness 1 (brittle, as the toughness sweep of the papers); brittleness at
  // violence 0.5, where the brittle slab breaks into a few dozen pieces.
  const auto points = bf::scene::runCalibration(violence, 1.0, brittleness, 0.5);
  const std::string csv = (fs::path(outDir) / "calibration.csv").string();
  bf::scene::writeCalibrationCsv(csv, points);
  {
    std::ofstream scene((fs::path(outDir) / "standard_drop.json").string());
    scene << bf::scene::kStandardDropJson << '\n';
  }
  std::printf("%-12s %9s %11s %11s %8s %7s %14s %9s %8s\n", "control", "violence", "brittleness",
              "toughness", "yield", "pieces", "weighted_vol", "plastic", "wall_s");
  for (const auto& p : points)
    std::printf("%-12s %9.3f %11.3f %11.4g %8.3g %7d %14.4g %9.3g %8.2f\n", p.control.c_str(),
                p.violence, p.brittleness, p.toughness, p.yield, p.pieces, p.weightedPieceVolume,
                p.plasticStrainMax, p.wallTime);
  std::string why;
  const bool monotone = bf::scene::calibrationMonotone(points, "violence", why);
  std::string whyB;
  const bool monotoneB = bf::scene::calibrationMonotone(points, "brittleness", whyB);
  std::printf("violence: %s\nbrittleness: %s\nwritten %s\n",
              monotone ? "monotone (more violence: more, smaller pieces)" : ("NOT monotone: " + why).c_str(),
              monotoneB ? "monotone (more brittle: more, smaller pieces)" : ("not monotone: " + whyB).c_str(),
              csv.c_str());
  return monotone ? 0 : 4;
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
  if (cmd == "calibrate") return calibrate(rest);
  if (cmd == "study") {
    std::string usage;
    const int rc = bf::study::studyCommand(rest, usage);
    if (!usage.empty()) throw UsageError(usage);
    return rc;
  }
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
