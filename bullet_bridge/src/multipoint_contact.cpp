#include "multipoint_contact.h"

#include <BulletCollision/CollisionDispatch/btCollisionDispatcher.h>
#include <BulletCollision/CollisionDispatch/btConvexConvexAlgorithm.h>
#include <BulletCollision/CollisionDispatch/btConvexPlaneCollisionAlgorithm.h>
#include <BulletCollision/CollisionDispatch/btDefaultCollisionConfiguration.h>
#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>

BF_BULLET_BEGIN

MultipointContact::MultipointContact(btDiscreteDynamicsWorld& world, bool planes, bool convex) {
  auto* dispatcher = dynamic_cast<btCollisionDispatcher*>(world.getDispatcher());
  if (dispatcher == nullptr) return;
  auto* config = dynamic_cast<btDefaultCollisionConfiguration*>(dispatcher->getCollisionConfiguration());
  if (config == nullptr) return;
  // The create functions the dispatcher holds are the configuration's own: setting their
  // iterations takes effect for the pairs made from now on.
  const auto* convexFunc = dynamic_cast<const btConvexConvexAlgorithm::CreateFunc*>(
      config->getCollisionAlgorithmCreateFunc(CONVEX_HULL_SHAPE_PROXYTYPE, CONVEX_HULL_SHAPE_PROXYTYPE));
  const auto* planeFunc = dynamic_cast<const btConvexPlaneCollisionAlgorithm::CreateFunc*>(
      config->getCollisionAlgorithmCreateFunc(CONVEX_HULL_SHAPE_PROXYTYPE, STATIC_PLANE_PROXYTYPE));
  if (convexFunc == nullptr || planeFunc == nullptr) return;
  convexIterations_ = convexFunc->m_numPerturbationIterations;
  convexThreshold_ = convexFunc->m_minimumPointsPerturbationThreshold;
  planeIterations_ = planeFunc->m_numPerturbationIterations;
  planeThreshold_ = planeFunc->m_minimumPointsPerturbationThreshold;
  if (convex) config->setConvexConvexMultipointIterations();
  if (planes) config->setPlaneConvexMultipointIterations();
  planes_ = planes;
  convex_ = convex;
  config_ = config;
}

MultipointContact::~MultipointContact() {
  if (config_ == nullptr) return;
  if (convex_) config_->setConvexConvexMultipointIterations(convexIterations_, convexThreshold_);
  if (planes_) config_->setPlaneConvexMultipointIterations(planeIterations_, planeThreshold_);
}

BF_BULLET_END
