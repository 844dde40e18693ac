// Bullet's FEM for the study. The set-up follows Bullet's own VolumetricDeformable example
// (examples/DeformableDemo), with the choices below written out in bulletSettings().
#include "study/bullet_run.h"
#include "study/cpu_clock.h"

#include <cmath>
#include <ctime>
#include <memory>
#include <set>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

// Bullet's own headers (btModifiedGramSchmidt, pulled in by the deformable solver) trip GCC's
// -Wmaybe-uninitialized in code that is not ours; silenced for these includes only.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <btBulletDynamicsCommon.h>
#include <BulletSoftBody/btDeformableBodySolver.h>
#include <BulletSoftBody/btDeformableGravityForce.h>
#include <BulletSoftBody/btDeformableMultiBodyConstraintSolver.h>
#include <BulletSoftBody/btDeformableMultiBodyDynamicsWorld.h>
#include <BulletSoftBody/btDeformableNeoHookeanForce.h>
#include <BulletSoftBody/btSoftBody.h>
#include <BulletSoftBody/btSoftBodyHelpers.h>
#include <BulletSoftBody/btSoftBodyRigidBodyCollisionConfiguration.h>
#pragma GCC diagnostic pop

#ifndef BT_USE_DOUBLE_PRECISION
#error "the study links the double-precision Bullet (pkg-config bullet-float64)"
#endif

namespace bf::study {

namespace {

constexpr double kMargin = 5e-3;  // soft body collision margin, metres

bool inBox(const Vec3& x, const Vec3& lo, const Vec3& hi) {
  return (x.array() >= lo.array()).all() && (x.array() <= hi.array()).all();
}

}  // namespace

nlohmann::json bulletSettings() {
  return {
      {"bullet_version", BT_BULLET_VERSION},
      {"precision", "double (BT_USE_DOUBLE_PRECISION, libBulletSoftBody-float64)"},
      {"world", "btDeformableMultiBodyDynamicsWorld, btDeformableBodySolver, "
                "btDeformableMultiBodyConstraintSolver, btSoftBodyRigidBodyCollisionConfiguration"},
      {"elastic_force", "btDeformableNeoHookeanForce (Smith et al. 2018 stable neo-Hookean)"},
      {"lame_mapping",
       "mu_bt = 4/3 mu, lambda_bt = lambda + 5/6 mu: Bullet's energy linearises to shear "
       "modulus 3/4 mu_bt and first Lame constant lambda_bt - 5/8 mu_bt, so these match "
       "this project's small-strain Lame constants (mu, lambda)"},
      {"damping",
       "m_mu_damp = 2 psi, m_lambda_damp = 2 phi (Bullet's viscous stress is "
       "2 mu_damp sym(dF/dt) + lambda_damp tr(dF/dt) I; ours is 2 psi nu + phi tr(nu) I with "
       "nu ~ 2 sym(dF/dt)); zero for the undamped bar and cantilever. No drag (m_cfg.drag 0)"},
      {"integrator",
       "setImplicit(true): backward Euler, elastic and damping forces implicit, gravity "
       "explicit; setLineSearch(false); setUseProjection(true) (constraints by projection, mass "
       "preconditioner, as Bullet's VolumetricDeformable example). The world's default "
       "setUseProjection(false) is unusable with setImplicit(true) in 3.24: the implicit branch "
       "never initialises the KKT preconditioner, the solve returns dv = 0 and no force acts "
       "(measured: a bar drifts at its initial velocity, a cantilever does not sag). Projection "
       "mode also turns on Bullet's strain limiting, which acts on face-rigid contacts only"},
      {"newton_iterations", 1},
      {"linear_solver",
       "conjugate gradients (btConjugateGradient), at most 300 iterations per Newton step, stops "
       "when r.z < SIMD_EPSILON min(1, r0.z0) (2.2e-16: in practice it runs to the 300-iteration "
       "cap unless converged to round-off); not changeable through Bullet's public API"},
      {"step", "stepSimulation(dt, 0): one internal step of exactly dt per call"},
      {"masses", "lumped rho V / 4 per tet corner, as this project's; pinned nodes get mass 0"},
      {"clamp", "nodes in the clamp region have mass 0 (Bullet's static nodes)"},
      {"ground",
       "a static btBoxShape rigid body (top face at y = 0, friction = the problem's); soft body "
       "links along the tet edges (for its node tree), "
       "collisions SDF_RD, kCHR = kKHR = 1, kDF = 1, collision margin 5 mm; contact solver as in the VolumetricDeformable example: m_deformable_erp 0.3, m_deformable_maxErrorReduction 200, m_leastSquaresResidualThreshold 1e-3, split impulse, 100 iterations; collisions SDF_RD | SDF_RDN, boundary faces "
       "generated; Bullet's contact is a velocity constraint without restitution"},
      {"deactivation", "disabled (DISABLE_DEACTIVATION, m_sleepingThreshold 0)"},
  };
}

Trajectory runBullet(const ProblemSetup& p, double dt) {
  btSoftBodyRigidBodyCollisionConfiguration config;
  btCollisionDispatcher dispatcher(&config);
  btDbvtBroadphase broadphase;
  btDeformableBodySolver solver;
  btDeformableMultiBodyConstraintSolver constraints;
  constraints.setDeformableSolver(&solver);
  btDeformableMultiBodyDynamicsWorld world(&dispatcher, &broadphase, &constraints, &config, &solver);
  const btVector3 g(p.gravity.x(), p.gravity.y(), p.gravity.z());
  world.setGravity(g);
  world.getWorldInfo().m_gravity = g;
  world.setImplicit(true);
  world.setLineSearch(false);
  world.setUseProjection(true);  // see bulletSettings(): the other mode does not move in 3.24
  // Contact solver settings of Bullet's VolumetricDeformable example.
  world.getSolverInfo().m_deformable_erp = 0.3;
  world.getSolverInfo().m_deformable_maxErrorReduction = 200;
  world.getSolverInfo().m_leastSquaresResidualThreshold = 1e-3;
  world.getSolverInfo().m_splitImpulse = true;
  world.getSolverInfo().m_numIterations = 100;

  // Ground: a static box whose top face is y = 0.
  std::unique_ptr<btBoxShape> groundShape;
  std::unique_ptr<btRigidBody> ground;
  if (p.ground) {
    groundShape = std::make_unique<btBoxShape>(btVector3(5, 1, 5));
    btTransform tr;
    tr.setIdentity();
    tr.setOrigin(btVector3(0, -1, 0));
    btRigidBody::btRigidBodyConstructionInfo info(0, nullptr, groundShape.get());
    info.m_startWorldTransform = tr;
    ground = std::make_unique<btRigidBody>(info);
    ground->setFriction(p.groundFriction);
    world.addRigidBody(ground.get());
  }

  // The problem's nodes, lumped masses and tets.
  const TetMesh& m = p.mesh;
  const int n = m.nodeCount();
  Eigen::VectorXd mass = Eigen::VectorXd::Zero(n);
  for (const Tet& t : m.tets) {
    const Vec3 a = m.nodes.col(t[0]);
    const double vol = (m.nodes.col(t[1]) - a).cross(m.nodes.col(t[2]) - a).dot(m.nodes.col(t[3]) - a) / 6.0;
    for (int k : t) mass[k] += p.material.density * vol / 4.0;
  }
  std::vector<btVector3> x(static_cast<std::size_t>(n));
  std::vector<btScalar> bm(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    x[i] = btVector3(m.nodes(0, i), m.nodes(1, i), m.nodes(2, i));
    bm[i] = p.clamp && inBox(m.nodes.col(i), p.clampMin, p.clampMax) ? 0.0 : mass[i];
  }
  auto* psb = new btSoftBody(&world.getWorldInfo(), n, x.data(), bm.data());
  for (const Tet& t : m.tets) psb->appendTetra(t[0], t[1], t[2], t[3]);
  psb->initializeDmInverse();
  // As btSoftBodyHelpers::CreateFromTetGenData does, but from a filled scratch (the rest state).
  btSoftBody::TetraScratch rest;
  rest.m_F.setIdentity();
  rest.m_trace = 3;
  rest.m_J = 1;
  rest.m_cofF.setIdentity();
  rest.m_corotation.setIdentity();
  psb->m_tetraScratches.resize(psb->m_tetras.size(), rest);
  psb->m_tetraScratchesTn.resize(psb->m_tetras.size(), rest);
  psb->setActivationState(DISABLE_DEACTIVATION);
  psb->m_sleepingThreshold = 0;
  psb->m_cfg.drag = 0;
  if (p.ground) {
    // Contact needs the boundary faces and, for its node tree, the tet edges as links (as
    // CreateFromTetGenData makes them; without links rebuildNodeTree never finishes). No
    // mass-spring force uses them.
    std::set<std::pair<int, int>> edges;
    for (const Tet& t : m.tets)
      for (int a = 0; a < 4; ++a)
        for (int b = a + 1; b < 4; ++b) edges.insert({std::min(t[a], t[b]), std::max(t[a], t[b])});
    for (const auto& e : edges) psb->appendLink(e.first, e.second, nullptr, false);
    btSoftBodyHelpers::generateBoundaryFaces(psb);
    psb->getCollisionShape()->setMargin(kMargin);
    psb->m_cfg.kKHR = 1;
    psb->m_cfg.kCHR = 1;
    psb->m_cfg.kDF = 1;
    psb->m_cfg.collisions = btSoftBody::fCollision::SDF_RD | btSoftBody::fCollision::SDF_RDN;
  } else {
    psb->m_cfg.collisions = 0;
  }
  if (p.initialVelocity.cols() == n)
    for (int i = 0; i < n; ++i) {
      const btVector3 v(p.initialVelocity(0, i), p.initialVelocity(1, i), p.initialVelocity(2, i));
      psb->m_nodes[i].m_v = v;
      psb->m_nodes[i].m_vn = v;
    }
  world.addSoftBody(psb);
  btDeformableNeoHookeanForce neo(4.0 / 3.0 * p.material.mu, p.material.lambda + 5.0 / 6.0 * p.material.mu, 0);
  neo.m_mu_damp = 2.0 * p.material.psi;
  neo.m_lambda_damp = 2.0 * p.material.phi;
  world.addForce(psb, &neo);
  btDeformableGravityForce gravity(g);
  if (p.gravity.squaredNorm() > 0) world.addForce(psb, &gravity);

  Trajectory tr;
  const long steps = std::max(1L, std::lround(p.duration / dt));
  Points pos(3, n);
  for (long s = 0; s < steps; ++s) {
    const double t0 = threadCpu();
    world.stepSimulation(dt, 0, dt);
    tr.cpuSeconds += threadCpu() - t0;
    double drift = 0;
    for (int i = 0; i < n; ++i) {
      const btVector3& xi = psb->m_nodes[i].m_x;
      pos.col(i) = Vec3(xi.x(), xi.y(), xi.z());
      drift = std::max(drift, (pos.col(i) - m.nodes.col(i)).cwiseAbs().maxCoeff());
    }
    ++tr.steps;
    if (!(drift < p.blowUpDisplacement)) {
      tr.stable = false;
      tr.note = "blew up: a node moved more than the problem's limit from rest";
      break;
    }
    tr.t.push_back(static_cast<double>(s + 1) * dt);
    tr.value.push_back(p.observe(m.nodes, pos, mass));
  }
  tr.simulated = tr.t.empty() ? 0.0 : tr.t.back();
  world.removeSoftBody(psb);
  delete psb;
  if (ground) world.removeRigidBody(ground.get());
  return tr;
}

}  // namespace bf::study
