#include "multipoint_contact.h"

#include <BulletCollision/CollisionDispatch/btCollisionDispatcher.h>
#include <BulletCollision/CollisionDispatch/btConvexConvexAlgorithm.h>
#include <BulletCollision/CollisionDispatch/btConvexPlaneCollisionAlgorithm.h>
#include <BulletCollision/CollisionDispatch/btDefaultCollisionConfiguration.h>
#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>

BF_BULLET_BEGIN

MultipointContact::MultipointContact(btDiscreteDynamicsWorld& world) {
  auto* dispatcher = dynamic_cast<btCollisionDispatcher*>(world.getDispatcher());
  if (dispatcher == nullptr) return;
  auto* config = dynamic_cast<btDefaultCollisionConfiguration*>(dispatcher->getCollisionConfiguration());
  if (config == nullptr) return;
  // The create functions the dispatcher holds are the configuration's own: setting their
  // iterations takes effect for the pairs made from now on.
  const auto* convex = dynamic_cast<const btConvexConvexAlgorithm::CreateFunc*>(
      config->getCollisionAlgorithmCreateFunc(CONVEX_HULL_SHAPE_PROXYTYPE, CONVEX_HULL_SHAPE_PROXYTYPE));
  const auto* plane = dynamic_cast<const btConvexPlaneCollisionAlgorithm::CreateFunc*>(
      config->getCollisionAlgorithmCreateFunc(CONVEX_HULL_SHAPE_PROXYTYPE, STATIC_PLANE_PROXYTYPE));
  if (convex == nullptr || plane == nullptr) return;
  convexIterations_ = convex->m_numPerturbationIterations;
  convexThreshold_ = convex->m_minimumPointsPerturbationThreshold;
  planeIterations_ = plane->m_numPerturbationIterations;
  planeThreshold_ = plane->m_minimumPointsPerturbationThreshold;
  config->setConvexConvexMultipointIterations();
  config->setPlaneConvexMultipointIterations();
  config_ = config;
}

MultipointContact::~MultipointContact() {
  if (config_ == nullptr) return;
  config_->setConvexConvexMultipointIterations(convexIterations_, convexThreshold_);
  config_->setPlaneConvexMultipointIterations(planeIterations_, planeThreshold_);
}

BF_BULLET_END
