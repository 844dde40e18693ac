cmake_minimum_required(VERSION 3.16)
project(BulletFracture VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

include(GNUInstallDirs)

option(BF_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(BF_BUILD_TESTS "Build the GoogleTest suite" ON)
option(BF_BUILD_BENCHMARKS "Build the Google Benchmark executable" ON)
option(BF_BUILD_DEMOS "Build the headless runner" ON)
option(BF_WERROR "Treat warnings as errors" ON)
option(BF_UNITY_BUILD "Compile each target's sources in batches of eight (a clean build in a
  third of the time; a one-file change rebuilds its batch)" ON)
if(BF_UNITY_BUILD)
  # Directory-scoped: only this project's targets, also when it is added with add_subdirectory.
  set(CMAKE_UNITY_BUILD ON)
  set(CMAKE_UNITY_BUILD_BATCH_SIZE 8)
endif()

# Warnings apply to the project's own targets only.
add_library(bf_warnings INTERFACE)
target_compile_options(bf_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor)
if(BF_WERROR)
  target_compile_options(bf_warnings INTERFACE -Werror)
endif()
# The installed libraries take the same options without linking bf_warnings: a static library
# exports even a PRIVATE link (as LINK_ONLY), and export() of the build tree keeps
# $<BUILD_INTERFACE:...>, so the link would name a target consumers do not have.
function(bf_target_warnings target)
  target_compile_options(${target} PRIVATE $<TARGET_PROPERTY:bf_warnings,INTERFACE_COMPILE_OPTIONS>)
endfunction()

if(BF_SANITIZE)
  # UBSan without its null and alignment checks: they put a test before every Eigen member call
  # and load, and were two fifths of this build's compile time (fem_body.cpp 76 s, 42 s
  # without). A null dereference still stops the run (ASan reports the SEGV); an unaligned
  # load is harmless on x86, and Eigen's own assertions check what it must have aligned.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize=null,alignment
                      -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
# The core's element loops run on WorldDef::threads threads (libgomp comes with g++).
find_package(OpenMP REQUIRED COMPONENTS CXX)

add_subdirectory(plugin)
add_subdirectory(bullet_bridge)
if(BF_BUILD_DEMOS)
  add_subdirectory(demos)
endif()
if(BF_BUILD_TESTS OR BF_BUILD_BENCHMARKS)
  enable_testing()
  add_subdirectory(tests)
endif()

# The CMake package: find_package(BulletFracture) from this build tree
# (-DBulletFracture_DIR=<build>) or from an install (cmake --install <build> --prefix <dir>).
# One export set per component, so a core-only consumer needs neither Bullet nor FCL.
set(BF_CMAKE_INSTALL_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/BulletFracture)
install(TARGETS bullet_fracture bullet_fracture_io EXPORT BulletFractureCore
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS bullet_fracture_bullet EXPORT BulletFractureBullet
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS bullet_fracture_bullet64 EXPORT BulletFractureBullet64
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY plugin/include/ bullet_bridge/include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
foreach(set Core Bullet Bullet64)
  install(EXPORT BulletFracture${set} NAMESPACE BulletFracture::
          FILE BulletFracture${set}Targets.cmake DESTINATION ${BF_CMAKE_INSTALL_DIR})
  export(EXPORT BulletFracture${set} NAMESPACE BulletFracture::
         FILE ${PROJECT_BINARY_DIR}/BulletFracture${set}Targets.cmake)
endforeach()

include(CMakePackageConfigHelpers)
# The config refers to nothing but its own directory, so the same file serves the build tree
# and the install.
configure_package_config_file(cmake/BulletFractureConfig.cmake.in
  ${PROJECT_BINARY_DIR}/BulletFractureConfig.cmake
  INSTALL_DESTINATION ${BF_CMAKE_INSTALL_DIR})
# 0.x: a new minor version may break the API.
write_basic_package_version_file(${PROJECT_BINARY_DIR}/BulletFractureConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/BulletFractureConfig.cmake
              ${PROJECT_BINARY_DIR}/BulletFractureConfigVersion.cmake
        DESTINATION ${BF_CMAKE_INSTALL_DIR})
