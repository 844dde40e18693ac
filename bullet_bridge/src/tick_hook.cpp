#include "tick_hook.h"

#include "bullet_fracture/bullet/fracture_system.h"
#include "bullet_fracture/error.h"

BF_BULLET_BEGIN

namespace {

// Bullet keeps the callback slots and the action list protected and offers no getter. A
// pointer to a protected member formed through a derived class is ordinary C++ and reads them
// without subclassing (or instantiating) the game's world.
struct WorldSlots : btDiscreteDynamicsWorld {
  static btInternalTickCallback btDynamicsWorld::*preTick() {
    return &WorldSlots::m_internalPreTickCallback;
  }
  static btAlignedObjectArray<btActionInterface*> btDiscreteDynamicsWorld::*actions() {
    return &WorldSlots::m_actions;
  }
};

}  // namespace

TickHook* TickHook::find(btDynamicsWorld& world) {
  auto* discrete = dynamic_cast<btDiscreteDynamicsWorld*>(&world);
  if (discrete == nullptr) return nullptr;
  const btAlignedObjectArray<btActionInterface*>& actions = discrete->*WorldSlots::actions();
  for (int i = 0; i < actions.size(); ++i)
    if (auto* hook = dynamic_cast<TickHook*>(actions[i])) return hook;
  return nullptr;
}

TickHook::TickHook(btDiscreteDynamicsWorld& world, FractureSystem& system)
    : world_(world), system_(system) {
  if (find(world) != nullptr)
    throw Error("FractureSystem: this btDiscreteDynamicsWorld already has a FractureSystem");
  game_ = world.*WorldSlots::preTick();
  world.*WorldSlots::preTick() = &TickHook::preTick;
  world.addAction(this);
}

TickHook::~TickHook() {
  if (world_.*WorldSlots::preTick() == &TickHook::preTick) world_.*WorldSlots::preTick() = game_;
  world_.removeAction(this);
}

void TickHook::preTick(btDynamicsWorld* world, btScalar dt) {
  TickHook* hook = find(*world);
  if (hook == nullptr) return;  // the hook is being torn down
  if (hook->game_ != nullptr) hook->game_(world, dt);
  hook->system_.substep(static_cast<double>(dt));
  hook->ran_ = true;
}

void TickHook::updateAction(btCollisionWorld*, btScalar dt) {
  if (!ran_) {
    // The game set its own pre-tick callback after we attached: chain it from now on and run
    // this substep's fracture step here (its forces reach Bullet one substep late, once).
    btInternalTickCallback current = world_.*WorldSlots::preTick();
    if (current != &TickHook::preTick) {
      game_ = current;
      world_.*WorldSlots::preTick() = &TickHook::preTick;
    }
    system_.substep(static_cast<double>(dt));
  }
  ran_ = false;
  system_.endTick();
}

BF_BULLET_END
