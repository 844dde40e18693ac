#pragma once
// Bullet's multipoint contact manifolds for convex shapes, on for the life of a FractureSystem
// (FractureSystemDef::multipointPlanes, multipointConvex).

#include "bullet_fracture/bullet/precision.h"

class btDiscreteDynamicsWorld;
class btDefaultCollisionConfiguration;

BF_BULLET_BEGIN

class MultipointContact {
 public:
  // Turns the world's plane-convex and/or convex-convex perturbation iterations on (Bullet's
  // 3 and 3), if its dispatcher uses a btDefaultCollisionConfiguration; otherwise nothing.
  MultipointContact(btDiscreteDynamicsWorld& world, bool planes, bool convex);
  // Puts back the iterations found.
  ~MultipointContact();
  MultipointContact(const MultipointContact&) = delete;
  MultipointContact& operator=(const MultipointContact&) = delete;

 private:
  btDefaultCollisionConfiguration* config_ = nullptr;
  bool planes_ = false, convex_ = false;
  int convexIterations_ = 0, convexThreshold_ = 3;  // the previous settings
  int planeIterations_ = 1, planeThreshold_ = 0;
};

BF_BULLET_END
