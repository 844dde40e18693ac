// Implicit against explicit on a cantilever (not a test: `build/tests/bf_cantilever`). A
// 0.5 m beam, 5 cm square, E = 1e8 Pa, 20 x 2 x 2 cells, clamped at one end and released from
// rest under gravity, undamped, for 2 s at 60 frames/s. The explicit run (automatic substeps,
// about 1.7e-5 s) is the reference trajectory. For each integrator setting it prints the wall
// time, substeps, CG iterations, the mean tip deflection over the second half (the static
// deflection the motion rings around) and the RMS difference of the per-frame tip deflection
// from the reference, relative to the static deflection.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <vector>

#include "bullet_fracture/world.h"
#include "study/cantilever_def.h"  // the beam, shared with `fracture-sim study`

namespace {

struct Run {
  std::vector<double> tip;  // per frame, metres (downward positive)
  double wall = 0.0;
  long substeps = 0, cg = 0, newton = 0;
};

Run run(bool implicit, double h, int newton, bf::ElementModel model = bf::ElementModel::StVenantKirchhoff) {
  bf::WorldDef wd = bf::defaultWorldDef();
  if (implicit) {
    wd.integrator.type = bf::IntegratorType::Implicit;
    wd.integrator.implicitDt = h;
    wd.integrator.newtonIterations = newton;
  }
  bf::World world(wd);
  bf::BodyDef def = bf::cantilever::bodyDef();
  def.material.model = model;
  bf::FemBody& b = world.addBody(bf::cantilever::mesh(20, 2), def);
  Run r;
  const auto t0 = std::chrono::steady_clock::now();
  for (int f = 0; f < 120; ++f) {
    world.step(1.0 / 60.0);
    double tip = 0;
    int c = 0;
    for (int i = 0; i < b.nodeCount(); ++i)
      if (bf::cantilever::atTip(b.nodes().restPositions(0, i))) {
        tip -= b.nodes().positions(1, i) - b.nodes().restPositions(1, i);
        ++c;
      }
    r.tip.push_back(tip / c);
  }
  r.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.substeps = static_cast<long>(world.substepCount());
  r.cg = b.implicitStats().cgIterations;
  r.newton = b.implicitStats().newtonIterations;
  return r;
}

double secondHalfMean(const std::vector<double>& v) {
  double s = 0;
  for (std::size_t i = v.size() / 2; i < v.size(); ++i) s += v[i];
  return s / static_cast<double>(v.size() - v.size() / 2);
}

}  // namespace

int main() {
  const Run ref = run(false, 0, 1);
  const double stat = secondHalfMean(ref.tip);
  std::printf("%-26s %8s %9s %8s %12s %14s\n", "integrator", "wall s", "substeps", "CG/solve",
              "static mm", "RMS err/static");
  std::printf("%-26s %8.2f %9ld %8s %12.4f %14s\n", "explicit (automatic)", ref.wall, ref.substeps, "-",
              1e3 * stat, "reference");
  struct Setting {
    const char* name;
    double h;
    int newton;
    bf::ElementModel model = bf::ElementModel::StVenantKirchhoff;
  };
  const bf::ElementModel co = bf::ElementModel::Corotational;
  for (const Setting& s : {Setting{"implicit 1/60 s, 1 Newton", 1.0 / 60, 1},
                           Setting{"implicit 1/60 s, 3 Newton", 1.0 / 60, 3},
                           Setting{"implicit 1/600 s", 1.0 / 600, 1},
                           Setting{"implicit 1/6000 s", 1.0 / 6000, 1},
                           Setting{"corotational 1/60 s", 1.0 / 60, 1, co},
                           Setting{"corotational 1/600 s", 1.0 / 600, 1, co}}) {
    const Run r = run(true, s.h, s.newton, s.model);
    double e = 0;
    for (std::size_t i = 0; i < r.tip.size(); ++i) e += (r.tip[i] - ref.tip[i]) * (r.tip[i] - ref.tip[i]);
    std::printf("%-26s %8.2f %9ld %8.1f %12.4f %14.3f\n", s.name, r.wall, r.substeps,
                static_cast<double>(r.cg) / static_cast<double>(r.newton), 1e3 * secondHalfMean(r.tip),
                std::sqrt(e / static_cast<double>(r.tip.size())) / stat);
  }
}
