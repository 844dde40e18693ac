#include "bullet_fracture/bullet/fracture_body.h"

#include "surface_shape.h"

BF_BULLET_BEGIN

FractureBodyDef defaultFractureBodyDef() { return FractureBodyDef{}; }

FractureBody::FractureBody(bf::FemBody& fem, const FractureBodyDef& def)
    : fem_(fem), def_(def), shape_(std::make_unique<FemSurfaceShape>(fem)) {
  auto object = std::make_unique<FractureCollisionObject>();
  object->setCollisionShape(shape_.get());
  // Moved by the FEM, not by Bullet; never deactivated, so its bounds follow it every substep.
  object->setCollisionFlags(object->getCollisionFlags() | btCollisionObject::CF_KINEMATIC_OBJECT |
                            btCollisionObject::CF_NO_CONTACT_RESPONSE);
  object->setActivationState(DISABLE_DEACTIVATION);
  object->setUserPointer(this);
  object_ = std::move(object);
}

FractureBody::~FractureBody() = default;

void FractureBody::updateBounds() { shape_->updateBounds(); }

BF_BULLET_END
