// Sleeping of bodies at rest (FemBody::isSleeping, SleepDef): a body whose nodes have all
// stayed slower than SleepDef::speed, or whose mass-weighted rms node speed has stayed under
// SleepDef::rmsSpeed, for SleepDef::time is not stepped until something wakes it. The test is on velocities, never on forces: the ground's penalty springs carry a resting
// body's weight for ever, but its velocities decay (the springs are damped).

#include "bullet_fracture/fem_body.h"

namespace bf {

namespace {

bool activeAt(const NodeConstraintDef& c, double t) { return t >= c.start && t < c.end; }

}  // namespace

void FemBody::wake() {
  sleeping_ = false;
  restingTime_ = 0.0;
  forcesValid_ = false;
}

void FemBody::sleep() {
  sleeping_ = true;
  asleepSince_ = lastStepEnd_;
  externalWritten_ = false;  // forces written before it settled do not wake it
}

bool FemBody::updateSleep(double t, double h) {
  if (sleeping_ || !sleepDef_.enabled) return sleeping_;
  lastStepEnd_ = t + h;
  for (const Constraint& c : constraints_)
    if (activeAt(c.def, t) && c.def.velocity != Vec3::Zero() && !c.nodes.empty()) {
      restingTime_ = 0.0;  // driven: moving by prescription, whatever its speed
      return false;
    }
  const double limit = sleepDef_.speed * sleepDef_.speed;
  const double* v = nodes_.velocities.data();
  const double* m = nodes_.mass.data();
  const Eigen::Index n = nodes_.velocities.cols();
  bool slow = true;
  double mv2 = 0.0, mass = 0.0;  // sum m |v|^2 and sum m: 2 KE and M
  for (Eigen::Index i = 0; i < n; ++i) {
    const double* q = v + 3 * i;
    const double s2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
    if (!(s2 < limit)) slow = false;  // NaN counts as moving
    mv2 += m[i] * s2;
    mass += m[i];
  }
  const double rms2 = sleepDef_.rmsSpeed * sleepDef_.rmsSpeed;
  if (!slow && !(mv2 < rms2 * mass)) {  // (NaN fails both)
    restingTime_ = 0.0;
    return false;
  }
  restingTime_ += h;
  if (restingTime_ >= sleepDef_.time) sleep();
  return sleeping_;
}

bool FemBody::wakeRequested(double t) {
  bool wakeUp = false;
  if (externalWritten_) {
    externalWritten_ = false;
    wakeUp = externalActive_ && (external_.array() != 0.0).any();
  }
  for (const Constraint& c : constraints_)
    wakeUp = wakeUp || activeAt(c.def, t) != activeAt(c.def, asleepSince_);
  return wakeUp;
}

}  // namespace bf
