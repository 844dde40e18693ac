#pragma once
/// \file bullet_run.h
/// Runs a study problem with Bullet 3.24's own FEM (double-precision build): a btSoftBody made
/// of the problem's very tets and nodes in a btDeformableMultiBodyDynamicsWorld, elastic force
/// btDeformableNeoHookeanForce. Only this file's .cpp includes Bullet.

#include <nlohmann/json.hpp>

#include "study/problem.h"

namespace bf::study {

/// Runs `p` in Bullet's deformable world with one stepSimulation(dt, 0) per step (exactly one
/// internal step of dt seconds), observing after each. A node farther than
/// p.blowUpDisplacement from rest ends the run as unstable. Fracture does not exist there, so
/// Trajectory::pieces is 1.
Trajectory runBullet(const ProblemSetup& p, double dt);

/// The settings runBullet uses, with what they mean (written to bullet_settings.json).
nlohmann::json bulletSettings();

}  // namespace bf::study
