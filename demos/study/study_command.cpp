#include "study/study_command.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "bullet_fracture/error.h"
#include "study/bullet_run.h"
#include "study/figures.h"
#include "study/study.h"

namespace bf::study {

int studyCommand(const std::vector<std::string>& args, std::string& usage) {
  namespace fs = std::filesystem;
  std::string outDir;
  bool quick = false, figures = false, versus = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    if (args[i] == "--out") {
      if (i + 1 >= args.size()) {
        usage = "--out needs a directory";
        return 2;
      }
      outDir = args[++i];
    } else if (args[i] == "--quick") {
      quick = true;
    } else if (args[i] == "--figures") {
      figures = true;
    } else if (args[i] == "--vs-bullet") {
      versus = true;
    } else {
      usage = "study: unknown argument '" + args[i] + "'";
      return 2;
    }
  }
  if (outDir.empty()) {
    usage = "study: --out DIR is required";
    return 2;
  }
  prepareOutputDir(outDir);
  if (versus) {  // the cantilever against Bullet alone, no trade plan
    const nlohmann::json f = measureVersusBullet(!quick, true);
    std::ofstream js((fs::path(outDir) / "vs_bullet.json").string());
    js << f.dump(2) << '\n';
    if (!js) throw Error(outDir + "/vs_bullet.json: cannot write");
    return 0;
  }
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<RunResult> results = runStudy(studyPlan(quick), true);
  const std::string csv = (fs::path(outDir) / "trade.csv").string();
  writeTradeCsv(csv, results);
  {
    std::ofstream js((fs::path(outDir) / "bullet_settings.json").string());
    js << bulletSettings().dump(2) << '\n';
    if (!js) throw Error(outDir + "/bullet_settings.json: cannot write");
  }
  std::string why;
  const std::string png = (fs::path(outDir) / "trade.png").string();
  if (plotTrade(csv, png, why))
    std::printf("written %s\n", png.c_str());
  else
    std::fprintf(stderr, "fracture-sim: study: %s (%s written)\n", why.c_str(), csv.c_str());
  if (figures) {
    const nlohmann::json f = measureFigures(!quick, true);
    std::ofstream js((fs::path(outDir) / "figures.json").string());
    js << f.dump(2) << '\n';
    if (!js) throw Error(outDir + "/figures.json: cannot write");
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("study: %zu runs, %.1f s wall; written %s\n", results.size(), wall, csv.c_str());
  return 0;
}

}  // namespace bf::study
