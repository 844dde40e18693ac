// The speed/accuracy study (demos/study/): a tiny plan run in-process. The CSV has its header
// and one row per run; errors are finite and non-negative; the explicit cantilever's error
// shrinks from the 5x1x1 to the nested 10x1x1 mesh (the static compliance of nested linear
// elements can only grow towards the exact one, and both lie below it); an explicit step at
// twice the stability limit is marked unstable with finite numbers; a bad --out is refused
// with a message naming it.
#ifdef BF_HAVE_STUDY

#include "study/study.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <unistd.h>
#include <vector>

#include <gtest/gtest.h>

#include "bullet_fracture/error.h"
#include "study/study_command.h"

namespace bf::study {
namespace {

namespace fs = std::filesystem;

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.push_back("");
  return out;
}

fs::path tempDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("bf-study-test-" + std::to_string(getpid()) + "-" + name);
  fs::remove_all(d);
  return d;
}

std::vector<RunSpec> tinyPlan() {
  auto make = [](ProblemKind k, std::array<int, 3> c, const char* integ, double dt) {
    RunSpec s;
    s.problem = k;
    s.cells = c;
    s.integrator = integ;
    s.dt = dt;
    return s;
  };
  const double T = barPeriod();
  std::vector<RunSpec> plan;
  plan.push_back(make(ProblemKind::BarWave, {10, 1, 1}, "explicit", 0.0));
  plan.push_back(make(ProblemKind::BarWave, {10, 1, 1}, "implicit", T / 16));
  plan.push_back(make(ProblemKind::BarWave, {10, 1, 1}, "bullet_neohookean", T / 16));
  RunSpec unstable = make(ProblemKind::BarWave, {10, 1, 1}, "explicit", 0.0);
  unstable.overLimit = 2.0;
  plan.push_back(unstable);
  plan.push_back(make(ProblemKind::Cantilever, {5, 1, 1}, "explicit", 0.0));
  plan.push_back(make(ProblemKind::Cantilever, {10, 1, 1}, "explicit", 0.0));
  RunSpec controlled = make(ProblemKind::BarWave, {10, 1, 1}, "explicit_controlled", 0.0);
  controlled.errorTolerance = 1e-3;
  plan.push_back(controlled);
  return plan;
}

TEST(Study, TinyPlanWritesOneFiniteRowPerRun) {
  const std::vector<RunSpec> plan = tinyPlan();
  const std::vector<RunResult> results = runStudy(plan, false);
  ASSERT_EQ(results.size(), plan.size());
  const fs::path dir = tempDir("csv");
  prepareOutputDir(dir.string());
  const std::string csv = (dir / "trade.csv").string();
  writeTradeCsv(csv, results);

  std::ifstream in(csv);
  std::string line;
  ASSERT_TRUE(std::getline(in, line));
  EXPECT_EQ(line, "problem,integrator,dt,tets,error,cpu_s_per_sim_s,stable,measured,reference,pieces,steps,note");
  std::vector<std::vector<std::string>> rows;
  while (std::getline(in, line)) rows.push_back(split(line));
  ASSERT_EQ(rows.size(), plan.size());
  for (std::size_t i = 0; i < rows.size(); ++i) {
    ASSERT_EQ(rows[i].size(), 12u) << "row " << i;
    EXPECT_EQ(rows[i][1], plan[i].integrator);
    for (int c : {2, 3, 4, 5, 6, 7, 8, 9, 10}) {
      const double v = std::stod(rows[i][c]);
      EXPECT_TRUE(std::isfinite(v)) << "row " << i << " column " << c << ": " << rows[i][c];
    }
    EXPECT_GE(std::stod(rows[i][4]), 0.0) << "row " << i;
    EXPECT_GT(std::stod(rows[i][5]), 0.0) << "row " << i;
  }
  // Stable runs are marked so; the bar's explicit and implicit periods are near the analytic.
  EXPECT_EQ(rows[0][6], "1");
  EXPECT_LT(results[0].error, 0.01);
  EXPECT_LT(results[1].error, 0.1);
  EXPECT_TRUE(results[2].stable);  // Bullet's backward Euler at T/16
  EXPECT_GT(results[2].measured, 0.0);
  // Twice the stability limit blows up, and says so.
  EXPECT_EQ(rows[3][6], "0");
  EXPECT_FALSE(results[3].stable);
  EXPECT_EQ(results[3].error, 1.0);
  // The explicit cantilever converges from below as the nested mesh is refined.
  EXPECT_TRUE(results[4].stable && results[5].stable);
  EXPECT_LT(results[5].error, results[4].error);
  EXPECT_LT(results[4].measured, results[5].measured);
  EXPECT_LT(results[5].measured, results[5].referenceValue);
  // Error control only ever shortens the substeps: as accurate, never fewer of them.
  EXPECT_TRUE(results[6].stable);
  EXPECT_LT(results[6].error, 0.01);
  EXPECT_GE(results[6].steps, results[0].steps);
  fs::remove_all(dir);
}

TEST(Study, BadOutputDirectoryIsRefusedByName) {
  const fs::path dir = tempDir("bad");
  fs::create_directories(dir);
  const fs::path file = dir / "a_file";
  { std::ofstream(file.string()) << "x"; }
  for (const fs::path& bad : {file, file / "sub"}) {
    try {
      prepareOutputDir(bad.string());
      ADD_FAILURE() << bad << " accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(bad.string()), std::string::npos) << e.what();
    }
  }
  std::string usage;
  EXPECT_EQ(studyCommand({"--quick"}, usage), 2);
  EXPECT_NE(usage.find("--out"), std::string::npos) << usage;
  usage.clear();
  EXPECT_EQ(studyCommand({"--out", dir.string(), "--bogus"}, usage), 2);
  EXPECT_NE(usage.find("--bogus"), std::string::npos) << usage;
  EXPECT_THROW(studyCommand({"--out", (file / "sub").string()}, usage), Error);
  fs::remove_all(dir);
}

TEST(Study, PlansAreWellFormed) {
  for (bool quick : {true, false}) {
    const std::vector<RunSpec> plan = studyPlan(quick);
    int bullet = 0, unstable = 0, references = 0, controlled = 0;
    for (const RunSpec& s : plan) {
      bullet += s.integrator == "bullet_neohookean";
      unstable += s.overLimit > 0;
      references += s.reference;
      EXPECT_TRUE(s.integrator == "explicit" || s.integrator == "explicit_controlled" ||
                  s.integrator == "implicit" || s.integrator == "implicit_corotational" ||
                  s.integrator == "bullet_neohookean");
      controlled += s.integrator == "explicit_controlled";
      if (s.integrator == "explicit_controlled") {
        EXPECT_GT(s.errorTolerance, 0.0);
        EXPECT_EQ(s.dt, 0.0) << "error control needs automatic substeps";
      } else if (s.integrator != "explicit") {
        EXPECT_GT(s.dt, 0.0);
      }
      if (s.integrator == "bullet_neohookean") {
        EXPECT_NE(s.problem, ProblemKind::SlabBreakable);
      }
    }
    EXPECT_GT(bullet, 0);
    EXPECT_GT(controlled, 0);
    EXPECT_EQ(unstable, 1);
    EXPECT_EQ(references, 2);  // the two slabs
  }
  EXPECT_LT(studyPlan(true).size(), studyPlan(false).size());
}

}  // namespace
}  // namespace bf::study

#endif  // BF_HAVE_STUDY
