# The Bullet bridge: everything that knows Bullet or FCL. Built twice, once against Debian's
# float Bullet and once against the double build; the public headers put every symbol in an
# inline namespace named after the precision (bullet/precision.h), so a program compiled for
# one and linked with the other fails to link instead of running with wrong layouts.
find_package(PkgConfig REQUIRED)
# The prefixes are the package's own: BulletFractureConfig.cmake makes PkgConfig::BF_BULLET and
# PkgConfig::BF_BULLET64 again for consumers, where plain BULLET could be taken already.
pkg_check_modules(BF_BULLET REQUIRED IMPORTED_TARGET bullet)
pkg_check_modules(BF_BULLET64 REQUIRED IMPORTED_TARGET bullet-float64)
# FCL's own config (its pkg-config file forces -std=c++11); target `fcl`.
find_package(fcl 0.7 REQUIRED CONFIG)

set(BF_BRIDGE_SOURCES
  src/fracture_system.cpp
  src/fracture_body.cpp
  src/rigid_shard.cpp
  src/surface_shape.cpp
  src/tick_hook.cpp
  src/shape_geometry.cpp
  src/rigid_coupling.cpp
  src/rigid_coupling_gather.cpp
  src/rigid_coupling_implicit.cpp
  src/rigid_coupling_support.cpp
  src/rigid_coupling_riders.cpp
  src/multipoint_contact.cpp
  src/tet_broadphase.cpp
  src/shard_builder.cpp
  src/resting_contact.cpp
  src/shard_sleep.cpp
)

# FCL stays PRIVATE; being static, the library still exports it as $<LINK_ONLY:fcl>, so the
# package config finds fcl for consumers too.
function(bf_add_bridge name export_name bullet)
  add_library(${name} STATIC ${BF_BRIDGE_SOURCES})
  target_include_directories(${name} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
    PRIVATE src)
  target_link_libraries(${name} PUBLIC bullet_fracture ${bullet} PRIVATE fcl)
  bf_target_warnings(${name})
  target_compile_options(${name} PRIVATE -fno-math-errno)
  set_target_properties(${name} PROPERTIES EXPORT_NAME ${export_name})
  add_library(BulletFracture::${export_name} ALIAS ${name})
endfunction()

bf_add_bridge(bullet_fracture_bullet bullet PkgConfig::BF_BULLET)
# The sanitizer pass (make test-sanitize) checks the bridge through double Bullet only: the code
# is the same, and the float build is tested in the optimised pass.
if(BF_SANITIZE)
  set_target_properties(bullet_fracture_bullet PROPERTIES EXCLUDE_FROM_ALL TRUE)
endif()
bf_add_bridge(bullet_fracture_bullet64 bullet64 PkgConfig::BF_BULLET64)
