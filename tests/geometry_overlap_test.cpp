// Overlap volume, centroid and gradient against independent exact ground truth.
//
// Ground truths: (1) clipping the OTHER cell by the tet's planes, on a triangle soup whose caps
// are ordered by angle (tests/support/geometry_oracles.h; the library clips the tet, on a
// fixed-capacity polyhedron with topologically chained caps); (2) inclusion-exclusion for a
// right-angled tet corner in a box corner; (3) the closed form of a tet cut by a plane
// (the truncated-simplex / cubic B-spline formula); (4) symmetry of tet-tet overlap.
//
// Tolerances. Volumes: a polyhedron with corners known to a few round-offs of L (the cells'
// size; coordinates are taken relative to a tet corner) has its volume to about
// 1e-15 L^3, so |V - V_ref| <= 1e-9 V_ref + 1e-14 L^3: relative 1e-9 for every overlap
// above 1e-5 L^3 and the round-off floor below. Centroids are compared where V > 1e-4 L^3
// (their round-off is 1e-15 L^4 / V). Gradient: central differences with step h; the volume
// is C^1 in the translation with a second derivative bounded by the summed edge length P of
// the two cells (the rate at which face areas change), which may jump where a vertex crosses a
// face, so |fd - g| <= h P always, and <= 1e-7 L^2 (truncation h^2 + round-off 1e-15 L^3 / h)
// for the samples without a jump within the step.
#include "bullet_fracture/geometry/overlap.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "bullet_fracture/error.h"
#include "support/geometry_oracles.h"
#include "support/helpers.h"

namespace bf {
namespace {

using geometry::Overlap;

double volumeTol(double vRef, double L) { return 1e-9 * vRef + 1e-14 * L * L * L; }

double signedVol(const Mat34& x) {
  const Vec3 e1 = x.col(1) - x.col(0), e2 = x.col(2) - x.col(0), e3 = x.col(3) - x.col(0);
  return e1.dot(e2.cross(e3)) / 6.0;
}

// A random tet of size about L around `centre`, not too flat (volume >= 0.02 L^3), of random
// orientation (half are negatively oriented: the functions accept both).
Mat34 randomTet(std::mt19937& rng, const Vec3& centre, double L) {
  std::uniform_real_distribution<double> v(-1.0, 1.0);
  for (;;) {
    Mat34 x;
    for (int k = 0; k < 4; ++k) x.col(k) = centre + L * Vec3(v(rng), v(rng), v(rng));
    if (std::abs(signedVol(x)) >= 0.02 * L * L * L) return x;
  }
}

Mat34 positive(Mat34 x) {
  if (signedVol(x) < 0.0) x.col(2).swap(x.col(3));
  return x;
}

// Outward planes of a tet (test-side, from the positively oriented corners).
std::array<std::pair<Vec3, double>, 4> tetPlanes(const Mat34& t) {
  const Mat34 x = positive(t);
  const int faces[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  std::array<std::pair<Vec3, double>, 4> out;
  for (int f = 0; f < 4; ++f) {
    const Vec3 a = x.col(faces[f][0]), b = x.col(faces[f][1]), c = x.col(faces[f][2]);
    const Vec3 n = (b - a).cross(c - a).normalized();
    out[f] = {n, n.dot(a)};
  }
  return out;
}

struct Truth {
  double volume;
  Vec3 centroid;
};

// The oracle's volume and centroid, summed about a corner of the result (about a far point the
// divergence-theorem sums cancel and lose digits).
Truth clipSoup(test::Soup s, const std::vector<std::pair<Vec3, double>>& planes) {
  for (const auto& [n, c] : planes) s = test::oracleClip(s, n, c);
  if (s.empty()) return {0.0, Vec3::Zero()};
  const Vec3 ref = s[0][0];
  const double v = test::oracleVolume(s, ref);
  return {v, v > 0.0 ? Vec3(ref + test::oracleMoment(s, ref) / v) : Vec3(Vec3::Zero())};
}

double edgeSum(const Mat34& x) {
  double s = 0.0;
  for (int i = 0; i < 4; ++i)
    for (int j = i + 1; j < 4; ++j) s += (x.col(i) - x.col(j)).norm();
  return s;
}

TEST(GeometryOverlap, TetBoxMatchesClippingTheBoxByTheTet) {
  std::mt19937 rng(201);
  std::uniform_real_distribution<double> u(0.0, 1.0), v(-1.0, 1.0);
  int partial = 0;
  for (int i = 0; i < 3000; ++i) {
    const Vec3 h(0.2 + 0.8 * u(rng), 0.2 + 0.8 * u(rng), 0.2 + 0.8 * u(rng));
    const double L = 0.2 + 1.3 * u(rng);
    const Mat34 tet =
        randomTet(rng, Vec3(1.5 * h.x() * v(rng), 1.5 * h.y() * v(rng), 1.5 * h.z() * v(rng)), L);
    const Overlap o = geometry::tetBoxOverlap(tet, h);
    std::vector<std::pair<Vec3, double>> planes;
    for (const auto& p : tetPlanes(tet)) planes.push_back(p);
    const Truth t = clipSoup(test::oracleBoxSoup(h), planes);
    const double scale = std::max(L, h.maxCoeff());
    ASSERT_NEAR(o.volume, t.volume, volumeTol(t.volume, scale)) << "pose " << i;
    if (t.volume > 1e-4 * scale * scale * scale) {
      EXPECT_LT((o.centroid - t.centroid).norm(), 1e-9 * scale) << "pose " << i;
    }
    const double full = std::min(std::abs(signedVol(tet)), 8.0 * h.prod());
    partial += t.volume > 1e-6 * full && t.volume < (1.0 - 1e-6) * full;
  }
  EXPECT_GT(partial, 1000);
}

// A tet with a right-angled corner in the box's corner -h, legs a, b, c along the axes: the
// part of the simplex {x, y, z >= 0, x/a + y/b + z/c <= 1} below x <= 2h_x, y <= 2h_y,
// z <= 2h_z is, by inclusion-exclusion over the violated bounds,
// (abc/6) sum_S (-1)^|S| max(0, 1 - sum_{i in S} 2h_i / leg_i)^3. Three of the tet's faces lie
// on the box's faces: coincident planes, every vertex of the cut on a box plane.
TEST(GeometryOverlap, TetBoxAxisAlignedCornerMatchesInclusionExclusion) {
  std::mt19937 rng(202);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int i = 0; i < 2000; ++i) {
    const Vec3 h(0.2 + 0.8 * u(rng), 0.2 + 0.8 * u(rng), 0.2 + 0.8 * u(rng));
    const Vec3 leg(h.x() * 5.0 * u(rng) + 1e-3, h.y() * 5.0 * u(rng) + 1e-3,
                   h.z() * 5.0 * u(rng) + 1e-3);
    // Which box corner (reflections keep the box; they flip the tet's orientation).
    const Vec3 s((rng() & 1) ? 1.0 : -1.0, (rng() & 1) ? 1.0 : -1.0, (rng() & 1) ? 1.0 : -1.0);
    Mat34 tet;
    tet.col(0) = Vec3::Zero();
    tet.col(1) = Vec3(leg.x(), 0, 0);
    tet.col(2) = Vec3(0, leg.y(), 0);
    tet.col(3) = Vec3(0, 0, leg.z());
    for (int k = 0; k < 4; ++k) tet.col(k) = s.cwiseProduct(Vec3(tet.col(k)) - h);
    double sum = 0.0;
    for (int mask = 0; mask < 8; ++mask) {
      double r = 1.0;
      int bits = 0;
      for (int a = 0; a < 3; ++a)
        if (mask & (1 << a)) r -= 2.0 * h[a] / leg[a], ++bits;
      if (r > 0.0) sum += (bits % 2 ? -1.0 : 1.0) * r * r * r;
    }
    const double truth = leg.prod() / 6.0 * sum;
    const double scale = std::max(leg.maxCoeff(), h.maxCoeff());
    EXPECT_NEAR(geometry::tetBoxOverlap(tet, h).volume, truth, volumeTol(truth, scale)) << i;
  }
}

TEST(GeometryOverlap, TetTetIsSymmetricAndMatchesClipping) {
  std::mt19937 rng(203);
  std::uniform_real_distribution<double> u(0.0, 1.0), v(-1.0, 1.0);
  int nonEmpty = 0;
  for (int i = 0; i < 4000; ++i) {
    const double La = 0.3 + u(rng), Lb = 0.3 + u(rng);
    const Vec3 far(1e3 * v(rng), 1e3 * v(rng), 1e3 * v(rng));  // far from the origin
    const Mat34 a = randomTet(rng, far, La);
    const Mat34 b = randomTet(rng, far + 0.6 * Vec3(v(rng), v(rng), v(rng)), Lb);
    const Overlap ab = geometry::tetTetOverlap(a, b), ba = geometry::tetTetOverlap(b, a);
    const double L = std::max(La, Lb);
    std::vector<std::pair<Vec3, double>> planes;
    for (const auto& p : tetPlanes(a)) planes.push_back(p);
    const Truth t = clipSoup(test::oracleTetSoup(positive(b)), planes);
    // The far offset costs 1e3 eps of absolute precision in the input corners themselves.
    const double tol = volumeTol(t.volume, L) + 1e-12 * L * L * L;
    ASSERT_NEAR(ab.volume, t.volume, tol) << "pair " << i;
    EXPECT_NEAR(ba.volume, ab.volume, tol) << "pair " << i;
    if (t.volume > 1e-4 * L * L * L) {
      EXPECT_LT((ab.centroid - t.centroid).norm(), 1e-9 * L) << "pair " << i;
      EXPECT_LT((ba.centroid - ab.centroid).norm(), 1e-9 * L) << "pair " << i;
      EXPECT_LT((ab.gradient + ba.gradient).norm(), 1e-9 * L * L) << "pair " << i;
      ++nonEmpty;
    }
  }
  EXPECT_GT(nonEmpty, 1000);
}

TEST(GeometryOverlap, TetPolytopeOfBoxEqualsTetBox) {
  std::mt19937 rng(204);
  std::uniform_real_distribution<double> u(0.0, 1.0), v(-1.0, 1.0);
  int nonEmpty = 0;
  for (int shape = 0; shape < 20; ++shape) {
    const Vec3 h(0.2 + 0.8 * u(rng), 0.2 + 0.8 * u(rng), 0.2 + 0.8 * u(rng));
    std::vector<Vec3> corners;
    for (int k = 0; k < 8; ++k)
      corners.emplace_back((k & 1) ? h.x() : -h.x(), (k & 2) ? h.y() : -h.y(),
                           (k & 4) ? h.z() : -h.z());
    const geometry::ConvexPolytope poly = geometry::convexHull(corners);
    for (int i = 0; i < 100; ++i) {
      const double L = 0.2 + 1.3 * u(rng);
      const Mat34 tet =
          randomTet(rng, Vec3(1.5 * h.x() * v(rng), 1.5 * h.y() * v(rng), 1.5 * h.z() * v(rng)), L);
      const Overlap ob = geometry::tetBoxOverlap(tet, h),
                    op = geometry::tetPolytopeOverlap(tet, poly);
      const double s = std::max(L, h.maxCoeff());
      // The same planes in another order: equal up to round-off.
      EXPECT_NEAR(op.volume, ob.volume, 1e-12 * ob.volume + 1e-14 * s * s * s);
      if (ob.volume > 1e-4 * s * s * s) {
        EXPECT_LT((op.centroid - ob.centroid).norm(), 1e-12 * s);
        EXPECT_LT((op.gradient - ob.gradient).norm(), 1e-12 * s * s);
        ++nonEmpty;
      }
    }
  }
  EXPECT_GT(nonEmpty, 1000);
}

TEST(GeometryOverlap, TetPolytopeOfRandomPointsMatchesClipping) {
  std::mt19937 rng(205);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0), v(-1.0, 1.0);
  int nonEmpty = 0;
  for (int shape = 0; shape < 20; ++shape) {
    std::vector<Vec3> pts;
    for (int k = 0; k < 40; ++k) pts.emplace_back(0.5 * g(rng), 0.4 * g(rng), 0.3 * g(rng));
    const geometry::ConvexPolytope poly = geometry::convexHull(pts);
    std::vector<std::pair<Vec3, double>> planes;
    for (int f = 0; f < poly.faceCount(); ++f) planes.push_back({poly.normals[f], poly.offsets[f]});
    for (int i = 0; i < 60; ++i) {
      const double L = 0.2 + 0.8 * u(rng);
      const Mat34 tet = randomTet(rng, Vec3(v(rng), 0.8 * v(rng), 0.6 * v(rng)), L);
      const Overlap o = geometry::tetPolytopeOverlap(tet, poly);
      const Truth t = clipSoup(test::oracleTetSoup(positive(tet)), planes);
      const double s = std::max(L, 1.0);
      ASSERT_NEAR(o.volume, t.volume, volumeTol(t.volume, s)) << "shape " << shape << " tet " << i;
      if (t.volume > 1e-4 * s * s * s) {
        EXPECT_LT((o.centroid - t.centroid).norm(), 1e-9 * s);
        ++nonEmpty;
      }
    }
  }
  EXPECT_GT(nonEmpty, 500);
}

// Tet cut by a plane: with signed vertex distances d_i (all distinct), the fraction of the
// volume where the distance is <= 0 is F = sum_{d_i < 0} (-d_i)^3 / prod_{j != i} (d_j - d_i),
// and translating the tet by delta shifts every d_i by n . delta, so the gradient is
// n V dF/ds = n V sum_{d_i < 0} -3 d_i^2 / prod_{j != i} (d_j - d_i). With one vertex inside (or
// one outside, by the complement) every factor has one sign and the formula is well
// conditioned; with two inside the two terms cancel like a divided difference, losing about
// log10(L / gap) digits, so those samples need a gap of at least 1e-3 L between distances.
TEST(GeometryOverlap, TetHalfspaceMatchesClosedForm) {
  std::mt19937 rng(206);
  std::uniform_real_distribution<double> u(0.0, 1.0), v(-1.0, 1.0);
  int counts[5] = {0, 0, 0, 0, 0};
  for (int i = 0; i < 4000; ++i) {
    const double L = 0.1 + u(rng);
    const Mat34 tet = randomTet(rng, Vec3(v(rng), v(rng), v(rng)), L);
    Vec3 n(v(rng), v(rng), v(rng));
    if (n.norm() < 0.1) continue;
    const double scale = 0.5 + 2.0 * u(rng);  // a non-unit normal
    const Vec3 nu = n.normalized();
    const double c = nu.dot(Vec3(tet.col(0))) + 1.5 * L * v(rng);
    std::array<double, 4> d;
    for (int k = 0; k < 4; ++k) d[k] = nu.dot(Vec3(tet.col(k))) - c;
    std::array<double, 4> sorted = d;
    std::sort(sorted.begin(), sorted.end());
    double gap = INFINITY;
    for (int k = 0; k < 3; ++k) gap = std::min(gap, sorted[k + 1] - sorted[k]);
    const int in =
        static_cast<int>(std::count_if(d.begin(), d.end(), [](double x) { return x < 0.0; }));
    if (in == 2 && gap < 1e-3 * L) continue;
    const double V = std::abs(signedVol(tet));
    double F = 0.0, dF = 0.0;
    if (in == 3) {
      const int o = static_cast<int>(std::max_element(d.begin(), d.end()) - d.begin());
      double prod = 1.0;
      for (int j = 0; j < 4; ++j)
        if (j != o) prod *= d[o] - d[j];
      F = 1.0 - d[o] * d[o] * d[o] / prod;
      dF = -3.0 * d[o] * d[o] / prod;
    } else if (in > 0 && in < 4) {
      for (int k = 0; k < 4; ++k) {
        if (d[k] >= 0.0) continue;
        double prod = 1.0;
        for (int j = 0; j < 4; ++j)
          if (j != k) prod *= d[j] - d[k];
        F += -d[k] * d[k] * d[k] / prod;
        dF += -3.0 * d[k] * d[k] / prod;
      }
    } else {
      F = in == 4 ? 1.0 : 0.0;
    }
    const Overlap o = geometry::tetHalfspaceOverlap(tet, scale * n.normalized(), scale * c);
    const double truth = V * F;
    EXPECT_NEAR(o.volume, truth, volumeTol(truth, L)) << "sample " << i << " (" << in << " inside)";
    if (in > 0 && in < 4) {
      EXPECT_LT((o.gradient - V * dF * nu).norm(), 1e-9 * L * L) << "sample " << i;
    } else {
      EXPECT_LT(o.gradient.norm(), 1e-14 * L * L);  // closed surface, or nothing
    }
    ++counts[in];
  }
  for (int k = 0; k <= 4; ++k) EXPECT_GT(counts[k], 200) << k << " vertices inside";
}

// Central differences of the volume with respect to translating the first cell.
template <typename VolumeOf>
void checkGradient(const char* what, const Overlap& o, const Mat34& tet, double P, double L,
                   VolumeOf volumeOf, int& smooth, int& total) {
  const double h = 1e-6 * L;
  for (int a = 0; a < 3; ++a) {
    Mat34 plus = tet, minus = tet;
    plus.row(a).array() += h;
    minus.row(a).array() -= h;
    const double fd = (volumeOf(plus) - volumeOf(minus)) / (2.0 * h);
    const double err = std::abs(fd - o.gradient[a]);
    EXPECT_LE(err, h * P + 1e-7 * L * L) << what << ", axis " << a;
    smooth += err <= 1e-7 * L * L;
    ++total;
  }
}

TEST(GeometryOverlap, GradientMatchesFiniteDifferences) {
  std::mt19937 rng(207);
  std::uniform_real_distribution<double> u(0.0, 1.0), v(-1.0, 1.0);
  std::vector<Vec3> pts;
  std::normal_distribution<double> g(0.0, 1.0);
  for (int k = 0; k < 30; ++k) pts.emplace_back(0.5 * g(rng), 0.4 * g(rng), 0.3 * g(rng));
  const geometry::ConvexPolytope poly = geometry::convexHull(pts);
  int smooth = 0, total = 0, used = 0;
  for (int i = 0; i < 4000 && used < 1200; ++i) {
    const int kind = i % 4;
    const double L = 0.3 + 0.7 * u(rng);
    const Mat34 tet = randomTet(rng, Vec3(0.7 * v(rng), 0.7 * v(rng), 0.7 * v(rng)), L);
    if (kind == 0) {
      const Mat34 other = randomTet(rng, Vec3(0.7 * v(rng), 0.7 * v(rng), 0.7 * v(rng)), L);
      const auto f = [&](const Mat34& x) { return geometry::tetTetOverlap(x, other).volume; };
      const Overlap o = geometry::tetTetOverlap(tet, other);
      if (o.volume < 1e-4 * L * L * L) continue;
      checkGradient("tet-tet", o, tet, edgeSum(tet) + edgeSum(other), L, f, smooth, total);
    } else if (kind == 1) {
      const Vec3 hb(0.3 + 0.5 * u(rng), 0.3 + 0.5 * u(rng), 0.3 + 0.5 * u(rng));
      const auto f = [&](const Mat34& x) { return geometry::tetBoxOverlap(x, hb).volume; };
      const Overlap o = geometry::tetBoxOverlap(tet, hb);
      if (o.volume < 1e-4 * L * L * L) continue;
      checkGradient("tet-box", o, tet, edgeSum(tet) + 4.0 * 2.0 * hb.sum(), L, f, smooth, total);
    } else if (kind == 2) {
      const auto f = [&](const Mat34& x) { return geometry::tetPolytopeOverlap(x, poly).volume; };
      const Overlap o = geometry::tetPolytopeOverlap(tet, poly);
      if (o.volume < 1e-4 * L * L * L) continue;
      double P = edgeSum(tet);
      for (int fc = 0; fc < poly.faceCount(); ++fc)
        for (int k = poly.faceStart[fc]; k < poly.faceStart[fc + 1]; ++k) {
          const int e = k + 1 < poly.faceStart[fc + 1] ? k + 1 : poly.faceStart[fc];
          P += 0.5 *
               (poly.vertices[poly.faceVertices[k]] - poly.vertices[poly.faceVertices[e]]).norm();
        }
      checkGradient("tet-polytope", o, tet, P, L, f, smooth, total);
    } else {
      const Vec3 n = Vec3(v(rng), v(rng), v(rng)).normalized();
      const double c = n.dot(Vec3(tet.col(0))) + L * v(rng);
      const auto f = [&](const Mat34& x) { return geometry::tetHalfspaceOverlap(x, n, c).volume; };
      const Overlap o = geometry::tetHalfspaceOverlap(tet, n, c);
      if (o.volume < 1e-4 * L * L * L) continue;
      checkGradient("tet-halfspace", o, tet, edgeSum(tet), L, f, smooth, total);
    }
    ++used;
  }
  EXPECT_GE(used, 1000);
  EXPECT_GE(smooth, total * 99 / 100) << smooth << " of " << total << " within 1e-7 L^2";
}

// Corners on a coarse grid against a grid-aligned box and each other: faces lying in each
// other's planes, corners on faces and edges. The overlap is continuous (translating the tet by
// delta changes the volume by at most |delta| times its surface area A), so the degenerate
// value must match the value after a random 1e-9 L translation, which is generic again and is
// checked against the oracle (whose angle-sorted caps are not made for coincident faces).
TEST(GeometryOverlap, DegenerateGridConfigurationsAreContinuous) {
  std::mt19937 rng(210);
  std::uniform_int_distribution<int> grid(-4, 4);
  std::uniform_real_distribution<double> v(-1.0, 1.0);
  const Vec3 h(0.5, 0.25, 0.75);
  int tested = 0, coincident = 0;
  for (int i = 0; i < 3000; ++i) {
    Mat34 x, y;
    for (int k = 0; k < 4; ++k) {
      x.col(k) = 0.25 * Vec3(grid(rng), grid(rng), grid(rng));
      y.col(k) = 0.25 * Vec3(grid(rng), grid(rng), grid(rng));
    }
    if (signedVol(x) == 0.0 || signedVol(y) == 0.0) continue;
    const Vec3 delta = 1e-9 * Vec3(v(rng), v(rng), v(rng));
    Mat34 xp = x;
    xp.colwise() += delta;
    double area = 0.0;
    for (const auto& f : test::oracleTetSoup(positive(x)))
      area += 0.5 * (f[1] - f[0]).cross(f[2] - f[0]).norm();
    const double tol = delta.norm() * area + 1e-14;
    std::vector<std::pair<Vec3, double>> planesX;
    for (const auto& p : tetPlanes(xp)) planesX.push_back(p);
    // Tet-box.
    const double vb = geometry::tetBoxOverlap(x, h).volume;
    const double vbp = geometry::tetBoxOverlap(xp, h).volume;
    EXPECT_NEAR(vb, vbp, tol) << "sample " << i;
    const Truth tb = clipSoup(test::oracleBoxSoup(h), planesX);
    EXPECT_NEAR(vbp, tb.volume, volumeTol(tb.volume, 1.0)) << "sample " << i;
    // Tet-tet, both ways.
    const double vt = geometry::tetTetOverlap(x, y).volume;
    EXPECT_NEAR(geometry::tetTetOverlap(y, x).volume, vt, 1e-14) << "sample " << i;
    const double vtp = geometry::tetTetOverlap(xp, y).volume;
    EXPECT_NEAR(vt, vtp, tol) << "sample " << i;
    const Truth tt = clipSoup(test::oracleTetSoup(positive(y)), planesX);
    EXPECT_NEAR(vtp, tt.volume, volumeTol(tt.volume, 1.0)) << "sample " << i;
    ++tested;
    coincident += vb > 0.0 && vb < std::abs(signedVol(x));
  }
  EXPECT_GT(tested, 2000);
  EXPECT_GT(coincident, 500);
}

TEST(GeometryOverlap, ContainedDisjointAndTouching) {
  Mat34 tet;
  tet << 0.1, 0.5, 0.1, 0.1,  //
      0.1, 0.1, 0.4, 0.1,     //
      0.1, 0.1, 0.1, 0.3;
  const double V = std::abs(signedVol(tet));
  const Vec3 centre = tet.rowwise().mean();
  // Inside the box: the whole tet, no gradient (the faces close up).
  const Overlap in = geometry::tetBoxOverlap(tet, Vec3(1, 1, 1));
  EXPECT_NEAR(in.volume, V, 1e-15);
  EXPECT_LT((in.centroid - centre).norm(), 1e-15);
  EXPECT_LT(in.gradient.norm(), 1e-15);
  // The other orientation gives the same.
  Mat34 flipped = tet;
  flipped.col(2).swap(flipped.col(3));
  EXPECT_NEAR(geometry::tetBoxOverlap(flipped, Vec3(1, 1, 1)).volume, V, 1e-15);
  // A box inside the tet: the box, no gradient (every face is the box's).
  Mat34 big;
  big << -10, 30, -10, -10,  //
      -10, -10, 30, -10,     //
      -10, -10, -10, 30;
  const Overlap box = geometry::tetBoxOverlap(big, Vec3(0.1, 0.2, 0.3));
  EXPECT_NEAR(box.volume, 8 * 0.1 * 0.2 * 0.3, 1e-14);
  EXPECT_LT(box.centroid.norm(), 1e-14);
  EXPECT_LT(box.gradient.norm(), 1e-13);
  // Disjoint, and touching along a face: nothing.
  const Overlap none = geometry::tetBoxOverlap(tet, Vec3(0.05, 0.05, 0.05));
  EXPECT_EQ(none.volume, 0.0);
  EXPECT_EQ(none.gradient, Vec3::Zero());
  const Overlap touch = geometry::tetBoxOverlap(tet, Vec3(0.1, 0.1, 0.1));
  EXPECT_EQ(touch.volume, 0.0);
  EXPECT_EQ(geometry::tetHalfspaceOverlap(tet, Vec3(1, 0, 0), 0.1).volume, 0.0);
  EXPECT_NEAR(geometry::tetHalfspaceOverlap(tet, Vec3(-1, 0, 0), -0.1).volume, V, 1e-15);
  // A tet against itself: itself.
  const Overlap self = geometry::tetTetOverlap(tet, tet);
  EXPECT_NEAR(self.volume, V, 1e-15);
  EXPECT_LT((self.centroid - centre).norm(), 1e-15);
  // A degenerate tet overlaps nothing.
  Mat34 flat = tet;
  flat.col(3) = flat.col(2);
  EXPECT_EQ(geometry::tetBoxOverlap(flat, Vec3(1, 1, 1)).volume, 0.0);
}

TEST(GeometryOverlap, PolytopeCapacityIsEnforced) {
  std::mt19937 rng(208);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Vec3> pts;
  for (int k = 0; k < 300; ++k) pts.push_back(Vec3(g(rng), g(rng), g(rng)).normalized());
  const geometry::ConvexPolytope ball = geometry::convexHull(pts);  // 596 faces
  // A tet around the whole ball is cut by every face: more than the capacity.
  Mat34 big;
  big << -5, 15, -5, -5,  //
      -5, -5, 15, -5,     //
      -5, -5, -5, 15;
  EXPECT_THROW(geometry::tetPolytopeOverlap(big, ball), Error);
  // A small tet near the surface meets a few faces only, and matches clipping.
  Mat34 small = randomTet(rng, Vec3(0.0, 0.0, 0.95), 0.1);
  std::vector<std::pair<Vec3, double>> planes;
  for (int f = 0; f < ball.faceCount(); ++f) planes.push_back({ball.normals[f], ball.offsets[f]});
  const Truth t = clipSoup(test::oracleTetSoup(positive(small)), planes);
  EXPECT_GT(t.volume, 0.0);
  EXPECT_NEAR(geometry::tetPolytopeOverlap(small, ball).volume, t.volume, volumeTol(t.volume, 1.0));
}

TEST(GeometryOverlap, DistributeForceKeepsForceAndMoment) {
  std::mt19937 rng(209);
  std::uniform_real_distribution<double> u(0.0, 1.0), v(-1.0, 1.0);
  for (int i = 0; i < 1000; ++i) {
    const Mat34 tet = randomTet(rng, Vec3(v(rng), v(rng), v(rng)), 0.5);
    // A random point inside: a convex combination of the corners.
    Eigen::Vector4d w(u(rng), u(rng), u(rng), u(rng));
    w /= w.sum();
    const Vec3 p = tet * w;
    const Vec3 f(v(rng), v(rng), v(rng));
    const Eigen::Vector4d b = geometry::barycentricCoordinates(tet, p);
    EXPECT_LT((b - w).norm(), 1e-12);
    const Mat34 fk = geometry::distributeForce(tet, p, f);
    EXPECT_LT((fk.rowwise().sum() - f).norm(), 1e-14);
    Vec3 moment = Vec3::Zero();
    for (int k = 0; k < 4; ++k) moment += Vec3(tet.col(k)).cross(Vec3(fk.col(k)));
    EXPECT_LT((moment - p.cross(f)).norm(), 1e-13);
  }
  Mat34 flat = Mat34::Zero();
  flat(0, 1) = 1.0;
  flat(1, 2) = 1.0;
  EXPECT_EQ(geometry::barycentricCoordinates(flat, Vec3(0.1, 0.1, 0.0)),
            Eigen::Vector4d::Constant(0.25));
}


// The per-face area vectors of a tet-tet overlap: they close (sum to zero), the first tet's
// add up to the gradient, and each one is the derivative of the volume under moving that face
// plane outward along its normal (central differences: the volume is piecewise polynomial in
// the offset, so the difference is exact up to round-off away from the polynomial's breaks).
TEST(GeometryOverlap, FaceAreasCloseAndAreFacePlaneDerivatives) {
  std::mt19937 rng(811);
  std::uniform_real_distribution<double> v(-1.0, 1.0);
  static constexpr int kFaces[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  // Moves the plane of face k (opposite corner k) of x outward by delta along its unit normal,
  // keeping the other three face planes: scales the tet about corner k, which they contain.
  const auto pushFace = [](Mat34 x, int k, double delta) {
    const Vec3 p = x.col(kFaces[k][0]);
    Vec3 n = (x.col(kFaces[k][1]) - p).cross(x.col(kFaces[k][2]) - p).normalized();
    if (n.dot(x.col(k) - p) > 0.0) n = -n;
    const double altitude = n.dot(p - x.col(k));
    const Vec3 apex = x.col(k);
    for (int j = 0; j < 3; ++j)
      x.col(kFaces[k][j]) = apex + (1.0 + delta / altitude) * (x.col(kFaces[k][j]) - apex);
    return std::make_pair(x, n);
  };
  int used = 0, smooth = 0, checked = 0;
  for (int i = 0; i < 3000 && used < 400; ++i) {
    const double L = 0.5;
    const Mat34 a = randomTet(rng, Vec3::Zero(), L);
    const Mat34 b = randomTet(rng, Vec3(0.4 * v(rng), 0.4 * v(rng), 0.4 * v(rng)), L);
    geometry::TetPairFaceAreas faces;
    const Overlap o = geometry::tetTetOverlap(a, b, &faces);
    if (o.volume < 1e-3 * L * L * L) continue;
    ++used;
    const Overlap plain = geometry::tetTetOverlap(a, b);
    EXPECT_EQ(plain.volume, o.volume);
    Vec3 sumFirst = Vec3::Zero(), sumAll = Vec3::Zero();
    for (int k = 0; k < 4; ++k) {
      sumFirst += faces.first[k];
      sumAll += faces.first[k] + faces.second[k];
    }
    EXPECT_LE((sumFirst - o.gradient).norm(), 1e-12 * L * L);
    EXPECT_LE(sumAll.norm(), 1e-12 * L * L);
    const double h = 1e-6 * L;
    for (int side = 0; side < 2; ++side)
      for (int k = 0; k < 4; ++k) {
        const auto [plusTet, n] = pushFace(side == 0 ? a : b, k, h);
        const Mat34 minusTet = pushFace(side == 0 ? a : b, k, -h).first;
        const double vp = side == 0 ? geometry::tetTetOverlap(plusTet, b).volume
                                    : geometry::tetTetOverlap(a, plusTet).volume;
        const double vm = side == 0 ? geometry::tetTetOverlap(minusTet, b).volume
                                    : geometry::tetTetOverlap(a, minusTet).volume;
        const Vec3& area = side == 0 ? faces.first[k] : faces.second[k];
        // The area vector is normal to its face, outward.
        EXPECT_LE((area - area.dot(n) * n).norm(), 1e-9 * L * L);
        EXPECT_GE(area.dot(n), -1e-12 * L * L);
        ++checked;
        if (std::abs((vp - vm) / (2.0 * h) - area.dot(n)) <= 1e-6 * L * L) ++smooth;
      }
  }
  EXPECT_GE(used, 300);
  EXPECT_GE(smooth, checked * 99 / 100) << smooth << " of " << checked;
}

}  // namespace
}  // namespace bf
