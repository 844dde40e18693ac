// Brittle fracture: the separation tensor on analytic cases, cracks that follow the stress,
// mesh validity after many splits, toughness, determinism.
#include <cmath>
#include <algorithm>
#include <array>
#include <map>
#include <random>
#include <set>

#include <gtest/gtest.h>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/separation.h"
#include "bullet_fracture/world.h"
#include "support/helpers.h"
#include "support/long_run.h"

namespace bf {
namespace {

constexpr double kDeg = M_PI / 180.0;

BodyDef breakable(double E, double nu, double psi, double toughness) {
  BodyDef d = defaultBodyDef();
  d.material = materialFromYoung(1000.0, E, nu, 0.0, psi);
  d.material.toughness = toughness;
  return d;
}

// Largest eigenvalue and its eigenvector.
std::pair<double, Vec3> leading(const Mat3& s) {
  Vec3 v;
  Mat3 w;
  kernels::symmetricEigen(s, v, w);
  return {v[2], w.col(2)};
}

int nodeNearest(const FemBody& b, const Vec3& p) {
  int best = 0;
  for (int i = 0; i < b.nodeCount(); ++i)
    if ((b.nodes().positions.col(i) - p).norm() < (b.nodes().positions.col(best) - p).norm()) best = i;
  return best;
}

TEST(SeparationTensor, UniaxialTensionPointsAlongTheAxis) {
  FemBody bar(test::irregularBox(Vec3(0.4, 0.1, 0.1), {8, 2, 2}, 0.25, 3), breakable(1e6, 0.3, 0, 1e9));
  // Uniaxial stress: stretch x by 1 %, contract the sides by nu of that.
  const Mat3 A = Vec3(1.01, 1 - 0.003, 1 - 0.003).asDiagonal();
  bar.positions() = A * bar.nodes().restPositions;
  const int mid = nodeNearest(bar, Vec3(0, 0, 0));
  const auto [value, dir] = leading(bar.separationTensor(mid));
  EXPECT_GT(value, 0.0);
  EXPECT_LT(std::acos(std::min(1.0, std::abs(dir.x()))), 1.0 * kDeg) << dir.transpose();
}

TEST(SeparationTensor, UniformCompressionHasNoPositiveEigenvalue) {
  FemBody box(test::irregularBox(Vec3(0.1, 0.1, 0.1), {3, 3, 3}, 0.25, 4), breakable(1e6, 0.3, 0, 1e9));
  box.positions() = 0.98 * box.nodes().restPositions;
  const int mid = nodeNearest(box, Vec3(0, 0, 0));
  const Mat3 s = box.separationTensor(mid);
  const auto [value, dir] = leading(s);
  // Scale: the compressive forces on the node are of order |sigma| h^2.
  const double scale = 1e6 * 0.02 * 0.033 * 0.033;
  EXPECT_LT(value, 1e-9 * scale) << s;
  EXPECT_LT(Vec3(Eigen::SelfAdjointEigenSolver<Mat3>(s).eigenvalues()).minCoeff(), -1e-3 * scale);
}

TEST(SeparationTensor, ANodePulledOneWayHasNearZeroSeparation) {
  // One element: every force on a node comes from one side, so S = 0 exactly.
  TetMesh one;
  one.nodes.resize(3, 4);
  one.nodes << 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1;
  one.tets = {{0, 1, 2, 3}};
  FemBody tet(one, breakable(1e6, 0.3, 0, 1e9));
  tet.positions().col(1) = Vec3(1.2, 0.1, 0.0);
  for (int k = 0; k < 4; ++k) EXPECT_LT(tet.separationTensor(k).norm(), 1e-12 * 1e6) << "node " << k;
  // Several elements all pulling a node the same way: the end node of a stretched bar, which
  // its elements only accelerate, separates far less than a node inside the bar.
  FemBody bar(makeBoxMesh(Vec3(0.4, 0.1, 0.1), {8, 2, 2}), breakable(1e6, 0.3, 0, 1e9));
  bar.positions() = Mat3(Vec3(1.01, 0.997, 0.997).asDiagonal()) * bar.nodes().restPositions;
  const double inside = leading(bar.separationTensor(nodeNearest(bar, Vec3(0, 0, 0)))).first;
  const double end = leading(bar.separationTensor(nodeNearest(bar, Vec3(0.2, 0, 0)))).first;
  EXPECT_LT(end, 0.05 * inside) << "end " << end << " inside " << inside;
}

// A bar pulled apart by velocity-driven end regions.
struct PulledBar {
  World world{[] {
    WorldDef wd = defaultWorldDef();
    wd.gravity = Vec3::Zero();
    return wd;
  }()};
  FemBody* bar = nullptr;
  explicit PulledBar(bool fracture, double toughness = 2.0) {
    BodyDef def = breakable(1e5, 0.25, 5.0, toughness);
    def.fracture.enabled = fracture;
    test::pullEndsApart(def, 0.19, 0.2);
    bar = &world.addBody(test::irregularBox(Vec3(0.4, 0.05, 0.05), {16, 2, 2}, 0.2, 7), def);
  }
};

TEST(BrittleFracture, PulledBarBreaksAcrossItsAxis) {
  PulledBar s(true);
  for (int f = 0; f < 30 && s.bar->pieceCount() < 2; ++f) s.world.step(1.0 / 120.0);
  ASSERT_GE(s.bar->pieceCount(), 2);
  EXPECT_GT(s.bar->fractureStats().events, 0);
  // Crack faces in rest space: their area-weighted mean normal (signed towards +x).
  const auto& faces = s.bar->surface();
  const auto& crack = s.bar->surfaceIsCrack();
  const Points& m = s.bar->nodes().restPositions;
  Vec3 sum = Vec3::Zero();
  for (std::size_t i = 0; i < faces.size(); ++i) {
    if (!crack[i]) continue;
    Vec3 n = (Vec3(m.col(faces[i][1])) - Vec3(m.col(faces[i][0]))).cross(Vec3(m.col(faces[i][2])) - Vec3(m.col(faces[i][0])));
    if (n.x() < 0) n = -n;
    sum += n;
  }
  ASSERT_GT(sum.norm(), 0.0);
  EXPECT_LT(std::acos(sum.normalized().x()), 5.0 * kDeg) << sum.normalized().transpose();
}

TEST(BrittleFracture, DisabledOrUnbreakableNeverBreaksAndRunsNoPass) {
  PulledBar off(false);
  PulledBar tough(true, std::numeric_limits<double>::infinity());
  for (int f = 0; f < 30; ++f) {
    off.world.step(1.0 / 120.0);
    tough.world.step(1.0 / 120.0);
  }
  for (const FemBody* b : {off.bar, tough.bar}) {
    EXPECT_FALSE(b->canFracture());
    EXPECT_EQ(b->pieceCount(), 1);
    EXPECT_EQ(b->fractureStats().passes, 0);
    EXPECT_EQ(b->fractureStats().events, 0);
  }
}

// Enclosed volume and closedness of each piece's boundary.
void expectManifoldPieces(const FemBody& b) {
  const auto& faces = b.surface();
  const auto& owner = b.surfaceElement();
  const Points& m = b.nodes().restPositions;
  std::vector<double> enclosed(static_cast<std::size_t>(b.pieceCount()), 0.0), volume(enclosed.size(), 0.0);
  std::vector<std::map<std::pair<int, int>, int>> directed(enclosed.size());
  for (std::size_t i = 0; i < faces.size(); ++i) {
    const int p = b.pieceOf()[owner[i]];
    const Tri& f = faces[i];
    enclosed[p] += Vec3(m.col(f[0])).dot(Vec3(m.col(f[1])).cross(Vec3(m.col(f[2])))) / 6.0;
    for (int k = 0; k < 3; ++k) ++directed[p][{f[k], f[(k + 1) % 3]}];
  }
  for (int e = 0; e < b.elementCount(); ++e) volume[b.pieceOf()[e]] += b.rest().volume[e];
  for (std::size_t p = 0; p < enclosed.size(); ++p) {
    EXPECT_NEAR(enclosed[p], volume[p], 1e-9 * volume[p]) << "piece " << p;
    for (const auto& [edge, count] : directed[p]) {
      ASSERT_EQ(count, 1) << "piece " << p << " edge " << edge.first << "-" << edge.second;
      ASSERT_EQ(directed[p].count({edge.second, edge.first}), 1u)
          << "piece " << p << " open or inconsistently wound at edge " << edge.first << "-" << edge.second;
    }
  }
}

// The piece labels are the connected components of the mesh (elements joined through shared
// nodes), found here from scratch: as many pieces as components, one label per component.
void expectPiecesAreComponents(const FemBody& b) {
  const auto ne = static_cast<std::size_t>(b.elementCount());
  std::vector<int> root(ne), elementOfNode(static_cast<std::size_t>(b.nodeCount()), -1);
  for (std::size_t e = 0; e < ne; ++e) root[e] = static_cast<int>(e);
  auto find = [&](int i) {
    while (root[static_cast<std::size_t>(i)] != i) i = root[static_cast<std::size_t>(i)];
    return i;
  };
  for (std::size_t e = 0; e < ne; ++e)
    for (std::int32_t v : b.rest().tets[e]) {
      int& first = elementOfNode[static_cast<std::size_t>(v)];
      if (first < 0) {
        first = static_cast<int>(e);
        continue;
      }
      const int a = find(first), c = find(static_cast<int>(e));
      if (a != c) root[static_cast<std::size_t>(std::max(a, c))] = std::min(a, c);
    }
  std::map<int, int> labelOf, componentOf;
  for (std::size_t e = 0; e < ne; ++e) {
    const int c = find(static_cast<int>(e)), l = b.pieceOf()[e];
    ASSERT_EQ(labelOf.emplace(c, l).first->second, l) << "a component with two labels, element " << e;
    ASSERT_EQ(componentOf.emplace(l, c).first->second, c) << "label " << l << " on two components";
  }
  EXPECT_EQ(static_cast<int>(labelOf.size()), b.pieceCount());
}

TEST(BrittleFracture, MeshStaysValidAfterAThousandForcedSplits) {
  BodyDef def = breakable(1e5, 0.3, 0.0, 1e9);
  FemBody b(test::irregularBox(Vec3(0.2, 0.2, 0.2), {4, 4, 4}, 0.25, 71), def);
  std::mt19937 rng(72);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < b.nodeCount(); ++i)
    for (int a = 0; a < 3; ++a) b.velocities()(a, i) = u(rng);
  const double mass0 = b.totalMass();
  const Vec3 p0 = b.linearMomentum();
  int done = 0, tried = 0;
  while (done < 1000 && tried < 20000) {
    ++tried;
    const int node = std::uniform_int_distribution<int>(0, b.nodeCount() - 1)(rng);
    const Vec3 n = Vec3(u(rng), u(rng), u(rng));
    const int nodesBefore = b.nodeCount(), elemsBefore = b.elementCount();
    if (!b.splitNode(node, n)) {
      ASSERT_EQ(b.nodeCount(), nodesBefore);
      ASSERT_EQ(b.elementCount(), elemsBefore);
      continue;
    }
    ++done;
    // The change report lists exactly what was appended.
    const MeshChange& c = b.lastChange();
    ASSERT_EQ(static_cast<int>(c.newNodes.size()), b.nodeCount() - nodesBefore);
    ASSERT_EQ(static_cast<int>(c.newElements.size()), b.elementCount() - elemsBefore);
    if (!c.newNodes.empty()) {
      ASSERT_EQ(c.newNodes.front(), nodesBefore);
    }
    for (std::int32_t e : c.changedElements) ASSERT_LT(e, elemsBefore);
    expectPiecesAreComponents(b);
    if (HasFatalFailure()) {
      printf("pieces wrong after split %d (node %d)\n", done, node);
      return;
    }
    if (getenv("BF_DEBUG_EVERY")) {
      expectManifoldPieces(b);
      if (HasFatalFailure() || HasNonfatalFailure()) {
        printf("failed after split %d (node %d)\n", done, node);
        return;
      }
    }
  }
  ASSERT_EQ(done, 1000) << "only " << done << " of " << tried << " random splits could be made";
  // Orientation and quality of every element, in rest and world space.
  for (int e = 0; e < b.elementCount(); ++e) {
    const Tet& t = b.rest().tets[e];
    const Points& m = b.nodes().restPositions;
    const Points& x = b.nodes().positions;
    ASSERT_GT(kernels::signedVolume(m.col(t[0]), m.col(t[1]), m.col(t[2]), m.col(t[3])), 0.0) << e;
    ASSERT_GT(kernels::signedVolume(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])), 0.0) << e;
    ASSERT_GE(kernels::tetQuality(m.col(t[0]), m.col(t[1]), m.col(t[2]), m.col(t[3])), def.fracture.qualityFloor) << e;
  }
  // Every face is shared by at most two tets (no hanging nodes: see the closed surfaces below).
  std::map<std::array<int, 3>, int> faceCount;
  for (const Tet& t : b.rest().tets)
    for (int k = 0; k < 4; ++k) {
      std::array<int, 3> f = {t[(k + 1) % 4], t[(k + 2) % 4], t[(k + 3) % 4]};
      std::sort(f.begin(), f.end());
      ++faceCount[f];
    }
  for (const auto& [f, count] : faceCount) ASSERT_LE(count, 2);
  expectManifoldPieces(b);
  EXPECT_NEAR(b.totalMass(), mass0, 1e-12 * mass0);
  EXPECT_LT((b.linearMomentum() - p0).norm(), 1e-12 * (p0.norm() + mass0));
  EXPECT_GT(b.pieceCount(), 1);
  // Piece bookkeeping adds up.
  double pieceMass = 0;
  int pieceTets = 0;
  for (const PieceInfo& p : b.pieces()) {
    pieceMass += p.mass;
    pieceTets += p.tets;
  }
  EXPECT_NEAR(pieceMass, mass0, 1e-12 * mass0);
  EXPECT_EQ(pieceTets, b.elementCount());
}

// A small slab dropped flat from 30 cm onto the ground; returns its piece count after 0.4 s.
int slabPieces(double toughness) {
  WorldDef wd = defaultWorldDef();
  wd.ground.enabled = true;
  World world(wd);
  BodyDef def = breakable(1e5, 0.25, 5.0, toughness);
  def.position = Vec3(0, 0.3, 0);
  // The sweep is about fracture alone; the pieces' contact with each other (fem_contact_test)
  // would cost ten times the rest here (a shattered slab's pieces press on each other), and
  // this test runs under the sanitizers too.
  def.selfContact = false;
  FemBody& slab = world.addBody(makeBoxMesh(Vec3(0.15, 0.02, 0.15), {6, 1, 6}), def);
  for (int f = 0; f < 24; ++f) world.step(1.0 / 60.0);
  EXPECT_TRUE(slab.nodes().positions.allFinite());
  return slab.pieceCount();
}

TEST(BrittleFracture, LowerToughnessNeverMakesFewerPieces) {
  BF_LONG_RUN();
  // The papers' toughness sweep: from unbreakable-in-practice down to shattering.
  const std::vector<double> toughness = {100.0, 2.0, 1.0, 0.8};
  std::vector<int> pieces;
  for (double t : toughness) pieces.push_back(slabPieces(t));
  EXPECT_EQ(pieces.front(), 1) << "the toughest slab must survive the drop";
  EXPECT_GE(pieces.back(), 5) << "the most brittle slab must shatter";
  for (std::size_t i = 1; i < pieces.size(); ++i)
    EXPECT_GE(pieces[i], pieces[i - 1]) << "toughness " << toughness[i] << " gave fewer pieces than "
                                        << toughness[i - 1];
}

std::uint64_t hashState(const FemBody& b) {
  const Points& x = b.nodes().positions;
  const Points& v = b.nodes().velocities;
  const std::uint64_t h = test::nodeStateHash(x, v);
  return test::fnv1a(b.rest().tets.data(), sizeof(Tet) * b.rest().tets.size(), h);
}

TEST(BrittleFracture, RunsWithFractureAreBitIdentical) {
  std::uint64_t hashes[2];
  for (auto& h : hashes) {
    PulledBar s(true);
    for (int f = 0; f < 20; ++f) s.world.step(1.0 / 120.0);
    ASSERT_GT(s.bar->fractureStats().events, 0);
    h = hashState(*s.bar);
  }
  EXPECT_EQ(hashes[0], hashes[1]);
}

TEST(BrittleFracture, CrackTipsSplitAgainInTheSameStep) {
  // A bar stretched well past its toughness everywhere: one pass with crack-tip rounds makes
  // more splits than one that only looks at the nodes found at its start, and some of them at
  // nodes the pass itself created.
  auto onePass = [](int rounds) {
    BodyDef def = breakable(1e5, 0.25, 0.0, 0.05);
    def.fracture.maxCrackTipRounds = rounds;
    def.fracture.maxSplitsPerStep = 1000;
    FemBody bar(test::irregularBox(Vec3(0.4, 0.05, 0.05), {16, 2, 2}, 0.2, 7), def);
    const int nodes0 = bar.nodeCount();
    bar.positions() = Mat3(Vec3(1.05, 0.99, 0.99).asDiagonal()) * bar.nodes().restPositions;
    ForceContext ctx;
    bar.computeForces(ctx);  // the force loop supplies the cheap bounds the pass filters with
    const int splits = bar.fracturePass();
    return std::make_pair(splits, bar.nodeCount() - nodes0);
  };
  const auto [withoutTips, nodesWithout] = onePass(0);
  const auto [withTips, nodesWith] = onePass(8);
  EXPECT_GT(withoutTips, 0);
  EXPECT_GT(withTips, withoutTips);
  EXPECT_GT(nodesWith, nodesWithout);
}

TEST(BrittleFracture, AnisotropicToughnessBreaksAlongTheWeakPlaneOnly) {
  // Toughness tensor weak for planes normal to x (the bar's axis), strong for others; the
  // same bar with the weak direction along z instead does not crack under the same stretch.
  BodyDef def = breakable(1e5, 0.25, 0.0, 1.0);
  def.material.anisotropicToughness = true;
  def.material.toughnessTensor = Vec3(0.05, 100.0, 100.0).asDiagonal();
  FemBody weakAlongAxis(test::irregularBox(Vec3(0.4, 0.05, 0.05), {16, 2, 2}, 0.2, 7), def);
  def.material.toughnessTensor = Vec3(100.0, 100.0, 0.05).asDiagonal();
  FemBody strongAlongAxis(test::irregularBox(Vec3(0.4, 0.05, 0.05), {16, 2, 2}, 0.2, 7), def);
  int splits[2];
  int i = 0;
  for (FemBody* b : {&weakAlongAxis, &strongAlongAxis}) {
    b->positions() = Mat3(Vec3(1.02, 0.995, 0.995).asDiagonal()) * b->nodes().restPositions;
    ForceContext ctx;
    b->computeForces(ctx);
    splits[i++] = b->fracturePass();
  }
  EXPECT_GT(splits[0], 0) << "weak across the axis: the stretched bar must crack";
  EXPECT_EQ(splits[1], 0) << "strong across the axis: it must not";
}

// A square plate (0.1 x 0.02 x 0.1 m, 8 x 1 x 8 cells, jittered) pulled apart equally along x and z by
// driven edge strips: equibiaxial tension, so an isotropic material has no preferred crack
// direction. The toughness tensor is weak (tau_w) for planes whose normal is `weak` and 20
// times stronger across. Returns the angle, in degrees, between `weak` and the area-weighted
// mean crack-face normal (rest space, each normal signed towards `weak`).
double meanCrackAngleToWeakAxis(const Vec3& weak) {
  WorldDef wd = defaultWorldDef();
  wd.gravity = Vec3::Zero();
  World world(wd);
  BodyDef def = breakable(1e5, 0.25, 5.0, 1.0);
  def.material.anisotropicToughness = true;
  const double tauWeak = 0.3, tauStrong = 20 * tauWeak;
  def.material.toughnessTensor = tauStrong * Mat3::Identity() + (tauWeak - tauStrong) * weak * weak.transpose();
  // Well-shaped cuts keep the stable step long (and the test short).
  def.fracture.qualityFloor = 0.3;
  def.fracture.snapDistance = def.fracture.snapEdge = 0.4;
  const double e = 0.05 - 1e-4, s = 0.035, v = 0.2;
  for (double side : {-1.0, 1.0}) {
    NodeConstraintDef cx, cz;
    cx.regionMin = Vec3(side > 0 ? e : -1.0, -1, -s);
    cx.regionMax = Vec3(side > 0 ? 1.0 : -e, 1, s);
    cx.velocity = Vec3(side * v, 0, 0);
    cz.regionMin = Vec3(-s, -1, side > 0 ? e : -1.0);
    cz.regionMax = Vec3(s, 1, side > 0 ? 1.0 : -e);
    cz.velocity = Vec3(0, 0, side * v);
    def.constraints.push_back(cx);
    def.constraints.push_back(cz);
  }
  FemBody& plate = world.addBody(test::irregularBox(Vec3(0.1, 0.02, 0.1), {8, 1, 8}, 0.2, 11), def);
  for (int f = 0; f < 40 && plate.pieceCount() < 2; ++f) world.step(1.0 / 240.0);
  EXPECT_GE(plate.pieceCount(), 2) << "the plate must crack";
  const auto& faces = plate.surface();
  const auto& crack = plate.surfaceIsCrack();
  const Points& m = plate.nodes().restPositions;
  Vec3 sum = Vec3::Zero();
  for (std::size_t i = 0; i < faces.size(); ++i) {
    if (!crack[i]) continue;
    Vec3 n = (Vec3(m.col(faces[i][1])) - Vec3(m.col(faces[i][0])))
                 .cross(Vec3(m.col(faces[i][2])) - Vec3(m.col(faces[i][0])));
    if (n.dot(weak) < 0) n = -n;
    sum += n;  // |n| is twice the face area
  }
  if (!(sum.norm() > 0.0)) return 180.0;
  return std::acos(std::min(1.0, sum.normalized().dot(weak))) / kDeg;
}

TEST(BrittleFracture, CracksPreferTheWeakDirectionOfAnisotropicToughness) {
  // Along a mesh axis, and at 30 degrees to it (so the mesh's own faces cannot explain it).
  for (const Vec3& weak : {Vec3(1, 0, 0), Vec3(0, 0, 1), Vec3(std::cos(30 * kDeg), 0, std::sin(30 * kDeg))}) {
    const double angle = meanCrackAngleToWeakAxis(weak);
    EXPECT_LT(angle, 20.0) << "weak axis " << weak.transpose();
  }
}

TEST(BrittleFracture, SplitsConcentratedAtOnePointStopAtTheSizeFloor) {
  // A crack tip that keeps splitting around one point would refine the mesh without end (and
  // the stable step with it); no element may become thinner than size_floor times the
  // original mesh's thinnest.
  BodyDef def = breakable(1e5, 0.3, 0.0, 1e9);
  def.fracture.sizeFloor = 0.2;
  FemBody b(test::irregularBox(Vec3(0.2, 0.2, 0.2), {3, 3, 3}, 0.25, 5), def);
  double floor = 1e9;
  for (double a : b.rest().minAltitude) floor = std::min(floor, a);
  floor *= def.fracture.sizeFloor;
  const double step0 = b.stableTimeStep(nullptr);
  std::mt19937 rng(6);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int made = 0;
  for (int i = 0; i < 400; ++i) {
    // The node nearest the centre, always: the worst case for refinement.
    int node = 0;
    for (int v = 0; v < b.nodeCount(); ++v)
      if (b.nodes().restPositions.col(v).norm() < b.nodes().restPositions.col(node).norm()) node = v;
    made += b.splitNode(node, Vec3(u(rng), u(rng), u(rng))) ? 1 : 0;
  }
  EXPECT_GT(made, 0);
  for (int e = 0; e < b.elementCount(); ++e) {
    const Tet& t = b.rest().tets[e];
    const Points& m = b.nodes().restPositions;
    ASSERT_GE(kernels::minAltitude(m.col(t[0]), m.col(t[1]), m.col(t[2]), m.col(t[3])), floor * (1 - 1e-12))
        << "element " << e;
  }
  // The stable step shrinks about with the thinnest altitude, so it stays above the size
  // floor's share of the original, allowing a factor 10 for shape (quality floor 0.1).
  EXPECT_GT(b.stableTimeStep(nullptr), 0.1 * def.fracture.sizeFloor * step0);
}

}  // namespace
}  // namespace bf
