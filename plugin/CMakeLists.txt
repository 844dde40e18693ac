# The engine-independent core: element kernels, mesh, body, world. No Bullet, no FCL.
add_library(bullet_fracture STATIC
  src/material.cpp
  src/tet_mesh.cpp
  src/defs.cpp
  src/fem_body.cpp
  src/world.cpp
  src/fem_contact.cpp
  src/implicit_solver.cpp
  src/implicit_assembly.cpp
  src/implicit_coarse.cpp
  src/implicit_cg.cpp
  src/block_sparse.cpp
  src/skyline_cholesky.cpp
  src/fracture.cpp
  src/remesher.cpp
  src/piece_extract.cpp
  src/geometry/convex_hull.cpp
  src/geometry/signed_distance.cpp
  src/geometry/overlap.cpp
  src/geometry/mass_properties.cpp
  src/geometry/aabb_tree.cpp
  src/plasticity.cpp
  src/sleep.cpp
  src/owner_plan.cpp
  src/page_populate.cpp
)
target_include_directories(bullet_fracture PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE src)
# The element loops run on WorldDef::threads threads through OpenMP (found at the top level).
target_link_libraries(bullet_fracture PUBLIC Eigen3::Eigen PRIVATE OpenMP::OpenMP_CXX)
bf_target_warnings(bullet_fracture)
target_compile_features(bullet_fracture PUBLIC cxx_std_17)
# Lets the compiler vectorise sqrt in the force loop; the core never reads errno.
target_compile_options(bullet_fracture PRIVATE -fno-math-errno)

# File formats are adapters: a separate library on top of the core.
add_library(bullet_fracture_io STATIC
  src/io/mesh_readers.cpp
  src/io/mesh_writers.cpp
)
target_include_directories(bullet_fracture_io PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE src)
target_link_libraries(bullet_fracture_io PUBLIC bullet_fracture)
bf_target_warnings(bullet_fracture_io)

# The names the installed package gives them (BulletFracture::core, BulletFracture::io), also
# usable when the project is added with add_subdirectory.
set_target_properties(bullet_fracture PROPERTIES EXPORT_NAME core)
set_target_properties(bullet_fracture_io PROPERTIES EXPORT_NAME io)
add_library(BulletFracture::core ALIAS bullet_fracture)
add_library(BulletFracture::io ALIAS bullet_fracture_io)
