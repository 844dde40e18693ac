#pragma once
// A sleeping fracture body as Bullet sees it (FractureBodyDef::staticWhenAsleep): a static
// triangle mesh of its surface where it fell asleep, with the body's friction and restitution.
// Rigid bodies resting on it are then solved by Bullet alone, in one solve with their contacts
// with each other and the ground, instead of by the coupling's penalty springs before Bullet's
// solver and Bullet's contacts after it (the two pulled a jammed shard back and forth every tick,
// so the shards in a crater never came to rest).

#include <memory>
#include <vector>

#include <BulletCollision/CollisionDispatch/btCollisionObject.h>
#include <BulletCollision/CollisionShapes/btBvhTriangleMeshShape.h>
#include <BulletCollision/CollisionShapes/btTriangleIndexVertexArray.h>
#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>

#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/fem_body.h"

BF_BULLET_BEGIN

// The mesh's collision object: the coupling leaves it out (the body it stands for is coupled
// through its nodes, by bf::FemContact, against other fracture bodies).
class RestCollisionObject : public btCollisionObject {};

class RestMesh {
 public:
  // Builds the mesh of `fem`'s surface as it is now and adds it to `world` (group, mask);
  // `owner` becomes the object's user pointer.
  RestMesh(btDiscreteDynamicsWorld& world, const bf::FemBody& fem, double friction, double restitution,
           int group, int mask, void* owner);
  // Removes it from the world.
  ~RestMesh();
  RestMesh(const RestMesh&) = delete;
  RestMesh& operator=(const RestMesh&) = delete;

  btCollisionObject* object() const { return object_.get(); }

 private:
  btDiscreteDynamicsWorld& world_;
  std::vector<btScalar> vertices_;  // 3 per surface node
  std::vector<int> indices_;        // 3 per surface triangle
  std::unique_ptr<btTriangleIndexVertexArray> array_;
  std::unique_ptr<btBvhTriangleMeshShape> shape_;
  std::unique_ptr<RestCollisionObject> object_;
};

BF_BULLET_END
