if(BF_BUILD_TESTS)
  find_package(GTest REQUIRED CONFIG)
  include(GoogleTest)
  # How ctest sees a test executable. 0: one ctest test per GoogleTest case (gtest_discover_tests),
  # so `ctest -R name` picks single cases. N > 0: N ctest tests per executable, each running
  # every N-th case in one process (GoogleTest's GTEST_TOTAL_SHARDS / GTEST_SHARD_INDEX).
  # `make test` uses shards: a process per case costs 0.1 s to start here and 0.25 s under
  # ASan, which was a third of the suite's time over its 700 cases.
  set(BF_TEST_SHARDS 0 CACHE STRING "ctest tests per test executable (0: one per GoogleTest case)")
  if(NOT BF_TEST_SHARDS MATCHES "^[0-9]+$")
    message(FATAL_ERROR "BF_TEST_SHARDS must be a whole number, not '${BF_TEST_SHARDS}'")
  endif()
  # bf_add_gtests(<target> <prefix of the cases' ctest names> <relative cost of a shard>)
  function(bf_add_gtests target prefix cost)
    if(BF_TEST_SHARDS EQUAL 0)
      gtest_discover_tests(${target} TEST_PREFIX "${prefix}" DISCOVERY_TIMEOUT 60
                           PROPERTIES TIMEOUT 600)
      return()
    endif()
    math(EXPR last "${BF_TEST_SHARDS} - 1")
    foreach(i RANGE ${last})
      set(name "${target}.shard_${i}_of_${BF_TEST_SHARDS}")
      add_test(NAME ${name} COMMAND ${target})
      # COST: ctest starts the longest shards first, so the short ones fill in at the end.
      set_tests_properties(${name} PROPERTIES TIMEOUT 1200 COST ${cost}
        ENVIRONMENT "GTEST_TOTAL_SHARDS=${BF_TEST_SHARDS};GTEST_SHARD_INDEX=${i}")
    endforeach()
  endfunction()
  # One file per module; every *_test.cpp here joins the suite.
  file(GLOB BF_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
  add_executable(bf_tests ${BF_TEST_SOURCES} support/test_main.cpp)
  # Tests may see the internals (src/) as well as the public headers.
  target_include_directories(bf_tests PRIVATE ${PROJECT_SOURCE_DIR}/plugin/src
                                              ${CMAKE_CURRENT_SOURCE_DIR})
  # OpenMP like the core: the tests include its internals (plugin/src/parallel.h).
  target_link_libraries(bf_tests PRIVATE bullet_fracture bullet_fracture_io GTest::gtest bf_warnings
                                         OpenMP::OpenMP_CXX)
  if(TARGET bf_scene)
    target_link_libraries(bf_tests PRIVATE bf_scene bf_render)
    add_dependencies(bf_tests fracture-sim)
    target_compile_definitions(bf_tests PRIVATE BF_HAVE_SCENE=1
      BF_FRACTURE_SIM="$<TARGET_FILE:fracture-sim>")
  endif()
  if(TARGET bf_study)
    target_link_libraries(bf_tests PRIVATE bf_study)
    target_compile_definitions(bf_tests PRIVATE BF_HAVE_STUDY=1)
  endif()
  target_compile_definitions(bf_tests PRIVATE BF_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(BF_SANITIZE)
    # The long runs (support/long_run.h) are left to the optimised build (make test runs both).
    target_compile_definitions(bf_tests PRIVATE BF_SANITIZED=1)
  endif()
  # Under the sanitizers the code under test (the libraries, the runner) is instrumented and the
  # tests' own code (set-up and checks) is not: it is linked with both runtimes, so every call
  # into the libraries is checked, and the tests compile in less than half the time (scene_test:
  # 59 s instrumented, 25 s not), which keeps `make test` within its budget. Uninstrumented at
  # -O1 with Eigen's assertions on, GCC 12 sees Eigen's aliasing check read the matrix being
  # constructed (element_kernels.h, `const Mat3 dEps = a + a.transpose()`) as a use before
  # initialisation; it compares addresses only, so that warning is off here. Eigen takes
  # malloc as 16-byte aligned unless __SANITIZE_ADDRESS__ is defined, so the uninstrumented code
  # is told what the instrumented code assumes: a matrix one side allocates, the other frees.
  function(bf_test_uninstrumented target)
    if(BF_SANITIZE)
      target_compile_options(${target} PRIVATE -fno-sanitize=all -Wno-maybe-uninitialized)
      target_compile_definitions(${target} PRIVATE EIGEN_MALLOC_ALREADY_ALIGNED=0)
    endif()
  endfunction()
  bf_test_uninstrumented(bf_tests)
  # The tests' own code is set-up and checks: -O1 compiles it about a quarter faster than -O3,
  # and the libraries under test keep the build type's optimisation.
  if(CMAKE_BUILD_TYPE STREQUAL "Release")
    target_compile_options(bf_tests PRIVATE -O1)
  endif()
  bf_add_gtests(bf_tests "" 100)

  # The Bullet bridge's tests, built against float and against double Bullet. Under the
  # sanitizers against double Bullet only: the code they check is the same, and the float
  # build's tests run in the optimised pass, so a second sanitized copy would only add minutes.
  file(GLOB BF_BRIDGE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bridge/*_test.cpp)
  set(BF_BRIDGE_TEST_PRECISIONS bullet bullet64)
  if(BF_SANITIZE)
    set(BF_BRIDGE_TEST_PRECISIONS bullet64)
  endif()
  foreach(prec ${BF_BRIDGE_TEST_PRECISIONS})
    add_executable(bf_${prec}_tests ${BF_BRIDGE_TEST_SOURCES} support/test_main.cpp)
    target_include_directories(bf_${prec}_tests PRIVATE ${PROJECT_SOURCE_DIR}/plugin/src
      ${PROJECT_SOURCE_DIR}/bullet_bridge/src ${CMAKE_CURRENT_SOURCE_DIR})
    target_link_libraries(bf_${prec}_tests PRIVATE bullet_fracture_${prec} GTest::gtest bf_warnings
                                                   OpenMP::OpenMP_CXX)
    if(CMAKE_BUILD_TYPE STREQUAL "Release")
      target_compile_options(bf_${prec}_tests PRIVATE -O1)
    endif()
    bf_test_uninstrumented(bf_${prec}_tests)
    bf_add_gtests(bf_${prec}_tests "${prec}." 50)
  endforeach()

  # Replaces the global operator new to count allocations, so it is its own executable.
  add_executable(bf_alloc_test alloc/step_allocation_test.cpp support/test_main.cpp)
  target_link_libraries(bf_alloc_test PRIVATE bullet_fracture GTest::gtest bf_warnings)
  bf_test_uninstrumented(bf_alloc_test)
  bf_add_gtests(bf_alloc_test "" 1)

  # The CMake package, used by a separate project (tests/consumer): found in the build tree,
  # and installed into a prefix under the build dir. A few seconds each (`ctest -L consumer`).
  # Not under the sanitizers: the consumer would have to link their runtimes too.
  if(NOT BF_SANITIZE)
    set(BF_CONSUMER_ARGS -DSOURCE=${CMAKE_CURRENT_SOURCE_DIR}/consumer
      -DSOURCE_TREE=${PROJECT_SOURCE_DIR} -DGENERATOR=${CMAKE_GENERATOR}
      -DCXX=${CMAKE_CXX_COMPILER} -DBUILD_TYPE=${CMAKE_BUILD_TYPE})
    add_test(NAME Consumer.BuildTree COMMAND ${CMAKE_COMMAND} ${BF_CONSUMER_ARGS}
      -DBINARY=${CMAKE_CURRENT_BINARY_DIR}/consumer-build-tree
      -DPACKAGE_DIR=${PROJECT_BINARY_DIR}
      -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer.cmake)
    add_test(NAME Consumer.Install COMMAND ${CMAKE_COMMAND} ${BF_CONSUMER_ARGS}
      -DBINARY=${CMAKE_CURRENT_BINARY_DIR}/consumer-install
      -DINSTALL_FROM=${PROJECT_BINARY_DIR} -DPREFIX=${CMAKE_CURRENT_BINARY_DIR}/consumer-prefix
      -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer.cmake)
    set_tests_properties(Consumer.BuildTree Consumer.Install PROPERTIES
      LABELS consumer TIMEOUT 300 COST 20)
  endif()
endif()

if(BF_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED CONFIG)
  add_executable(bf_bench bench/kernels_bench.cpp bench/threads_bench.cpp bench/sleep_bench.cpp bench/cg_kernels_bench.cpp)
  target_include_directories(bf_bench PRIVATE ${PROJECT_SOURCE_DIR}/plugin/src ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(bf_bench PRIVATE bullet_fracture benchmark::benchmark bf_warnings OpenMP::OpenMP_CXX)
  # Implicit against explicit on a cantilever: cost and error (plain program, no benchmark lib).
  add_executable(bf_cantilever bench/cantilever_compare.cpp)
  # The beam is demos/study/cantilever_def.h, shared with the speed/accuracy study.
  target_include_directories(bf_cantilever PRIVATE ${PROJECT_SOURCE_DIR}/demos)
  target_link_libraries(bf_cantilever PRIVATE bullet_fracture bf_warnings)
  # Matrix-free against assembled for the implicit operator (uses the solver's internals).
  add_executable(bf_operator_compare bench/implicit_operator_compare.cpp)
  target_include_directories(bf_operator_compare PRIVATE ${PROJECT_SOURCE_DIR}/plugin/src)
  target_link_libraries(bf_operator_compare PRIVATE bullet_fracture bf_warnings OpenMP::OpenMP_CXX)
  # Issue 6's figure: a 10k-tet slab shattered by a Bullet ball, ms per 1/60 s frame.
  add_executable(bf_shatter_bench bench/shatter_bench.cpp)
  target_include_directories(bf_shatter_bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(bf_shatter_bench PRIVATE bullet_fracture_bullet benchmark::benchmark bf_warnings)
  # What sleeping saves in a Bullet world (bf_bench's sleep scene on a Bullet ground).
  add_executable(bf_bullet_bench bench/bullet_sleep_bench.cpp)
  target_include_directories(bf_bullet_bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(bf_bullet_bench PRIVATE bullet_fracture_bullet benchmark::benchmark bf_warnings)
  # Not part of `all` (so `make test` does not compile them): `make bench` builds this target.
  set(BF_BENCH_TARGETS bf_bench bf_cantilever bf_operator_compare bf_shatter_bench bf_bullet_bench)
  set_target_properties(${BF_BENCH_TARGETS} PROPERTIES EXCLUDE_FROM_ALL TRUE)
  add_custom_target(benchmarks DEPENDS ${BF_BENCH_TARGETS})
endif()
