# The scene format and the headless runner `fracture-sim`, on top of the core and its I/O.
find_package(nlohmann_json 3 REQUIRED CONFIG)

# The off-screen renderer (OSMesa, libpng): pictures of snapshots the runner fills. Only the
# demos use it; the core and the bridge know nothing of it.
find_package(PkgConfig REQUIRED)
pkg_check_modules(BF_OSMESA REQUIRED IMPORTED_TARGET osmesa)
find_package(PNG REQUIRED)
add_library(bf_render STATIC
  render/snapshot.cpp
  render/camera.cpp
  render/tessellate.cpp
  render/renderer.cpp
  render/png_io.cpp
  render/label.cpp
  render/contact_sheet.cpp
)
target_include_directories(bf_render PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
# The core only for bf::Error (error.h) and Eigen.
target_link_libraries(bf_render PUBLIC bullet_fracture PRIVATE PkgConfig::BF_OSMESA PNG::PNG bf_warnings)

# Scene parsing and running, a library so the tests can drive it in-process.
add_library(bf_scene STATIC
  scene/scene.cpp
  scene/run.cpp
  scene/calibrate.cpp
  scene/pictures.cpp
  scene/mesh_cache.cpp
  scene/hollow_mesh.cpp
)
target_include_directories(bf_scene PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(bf_scene
  PUBLIC bullet_fracture bullet_fracture_io bf_render nlohmann_json::nlohmann_json
  PRIVATE bullet_fracture_bullet64 bf_warnings)  # double Bullet: scenes with rigid_bodies
# Meshes made by gmsh from the scenes' .geo files are cached in the build folder.
# make test-sanitize points its build at the optimised build's cache, so the pass meshes nothing
# twice (entries are keyed by their inputs and written atomically).
set(BF_MESH_CACHE_DIR "${PROJECT_BINARY_DIR}/mesh_cache" CACHE PATH
    "Where fracture-sim caches the meshes gmsh makes (default for --mesh-cache)")
target_compile_definitions(bf_scene PRIVATE BF_MESH_CACHE_DIR="${BF_MESH_CACHE_DIR}")

# The speed/accuracy study (`fracture-sim study`): this project's integrators and Bullet's own
# FEM (double Bullet, BulletSoftBody-float64 through pkg-config bullet-float64) on the same meshes.
add_library(bf_study STATIC
  study/problem.cpp
  study/native_run.cpp
  study/bullet_run.cpp
  study/study.cpp
  study/figures.cpp
  study/study_command.cpp
)
target_include_directories(bf_study PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(bf_study
  PUBLIC bullet_fracture nlohmann_json::nlohmann_json
  PRIVATE bullet_fracture_bullet64 bf_warnings)  # double Bullet: its include flags and libraries
target_compile_definitions(bf_study PRIVATE
  BF_PLOT_SCRIPT="${PROJECT_SOURCE_DIR}/scripts/plot-trade.py")

add_executable(fracture-sim fracture_sim.cpp)
target_link_libraries(fracture-sim PRIVATE bf_scene bf_study bf_warnings)
# `make demo` calls build/demos/fracture-sim: keep it there whatever the generator's default.
set_target_properties(fracture-sim PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})

# The one-screen example for game developers (float Bullet, like most games).
add_executable(hello_fracture hello_fracture.cpp)
target_link_libraries(hello_fracture PRIVATE bullet_fracture_bullet bf_warnings)
set_target_properties(hello_fracture PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
# Not in the sanitizer pass, which builds no float bridge (bullet_bridge/CMakeLists.txt).
if(BF_SANITIZE)
  set_target_properties(hello_fracture PROPERTIES EXCLUDE_FROM_ALL TRUE)
endif()
