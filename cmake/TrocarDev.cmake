# Helpers for trocar's own tests, examples and benchmarks (not installed).
#
# Build cost is part of the CI budget (docs/index.md, "Build and CI cost"): every module's tests
# are one executable built by trocar_add_module_test(), which compiles the module's test files as
# one translation unit (a unity build) on top of a shared precompiled header, so each heavy
# template (an Eigen decomposition, the ellipse fit, a detector) is instantiated and optimised
# once per module instead of once per file.

add_library(trocar_warnings INTERFACE)
target_compile_options(trocar_warnings INTERFACE -Wall -Wextra -Wpedantic)

option(TROCAR_UNITY_TESTS "Compile each module's test files as one translation unit" ON)
option(TROCAR_TEST_PCH "Precompile GoogleTest and Eigen once for all test executables" ON)

if(TROCAR_BUILD_TESTS)
  find_package(GTest REQUIRED)
  add_library(trocar_test_support OBJECT ${PROJECT_SOURCE_DIR}/tests/support/alloc_counter.cpp)
  target_include_directories(trocar_test_support PUBLIC ${PROJECT_SOURCE_DIR}/tests/support)
  target_link_libraries(trocar_test_support PUBLIC trocar trocar_warnings GTest::gtest GTest::gtest_main)
endif()

# The precompiled header every test executable reuses. REUSE_FROM needs the flags of the tests,
# so it is built by a target made like them, in the directory of the first test (whose directory
# definitions, such as TROCAR_SANITIZE, it then shares). Only what the tests include anyway:
# GoogleTest, Eigen and the standard library, never a trocar header (a test still includes what
# it uses; the header check proves that each header does).
function(_trocar_test_pch_target)
  set(_src ${PROJECT_BINARY_DIR}/trocar_test_pch.cpp)
  file(CONFIGURE OUTPUT ${_src} CONTENT "// Builds the tests' precompiled header.\n")
  add_library(trocar_test_pch OBJECT ${_src})
  target_link_libraries(trocar_test_pch PRIVATE trocar GTest::gtest trocar_warnings)
  target_precompile_headers(trocar_test_pch PRIVATE <gtest/gtest.h> <Eigen/Dense> <algorithm> <array>
                            <cmath> <cstdint> <cstdio> <limits> <numbers> <optional> <random> <vector>)
endfunction()

# trocar_add_module_test(<name> LABELS <label>... SOURCES <src>... [ALONE <src>...]
#                        [LIBS <lib>...] [TIMEOUT <s>] [COST <s>])
# One test executable per module (tests/<module>/CMakeLists.txt). SOURCES are compiled as one
# translation unit when TROCAR_UNITY_TESTS is on; a file that cannot share one with the others
# (two files defining the same helper in an anonymous namespace) goes under ALONE and is compiled
# on its own. COST is the test's run time in seconds on the release build, so that a parallel
# ctest on a fresh build directory starts the longest tests first.
function(trocar_add_module_test name)
  cmake_parse_arguments(ARG "" "TIMEOUT;COST" "LABELS;SOURCES;ALONE;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES} ${ARG_ALONE})
  # An object library, so that its operator new replacement is always linked in.
  target_link_libraries(${name} PRIVATE trocar_test_support GTest::gtest GTest::gtest_main trocar trocar_warnings ${ARG_LIBS})
  if(TROCAR_UNITY_TESTS)
    set_target_properties(${name} PROPERTIES UNITY_BUILD ON UNITY_BUILD_MODE BATCH UNITY_BUILD_BATCH_SIZE 0)
    if(ARG_ALONE)
      set_source_files_properties(${ARG_ALONE} TARGET_DIRECTORY ${name} PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
    endif()
  endif()
  if(TROCAR_TEST_PCH)
    if(NOT TARGET trocar_test_pch)
      _trocar_test_pch_target()
    endif()
    target_precompile_headers(${name} REUSE_FROM trocar_test_pch)
  endif()
  add_test(NAME ${name} COMMAND ${name} --gtest_color=no)
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 600)
  endif()
  set_tests_properties(${name} PROPERTIES LABELS "${ARG_LABELS}" TIMEOUT ${ARG_TIMEOUT}
                                          WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  if(ARG_COST)
    set_tests_properties(${name} PROPERTIES COST ${ARG_COST})
  endif()
endfunction()

# trocar_add_test(<name> LABELS <label>... SOURCES <src>... [LIBS <lib>...] [TIMEOUT <s>])
# The former name, kept so that a branch written against it still configures.
function(trocar_add_test name)
  trocar_add_module_test(${name} ${ARGN})
endfunction()

# trocar_add_example(<name> SOURCES <src>... [LIBS <lib>...])
function(trocar_add_example name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE trocar trocar_warnings ${ARG_LIBS})
endfunction()

# trocar_add_benchmark(<name> SOURCES <src>... [LIBS <lib>...])
# Each benchmark also gets a smoke test (label bench) that runs every case very briefly.
function(trocar_add_benchmark name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  find_package(benchmark REQUIRED)
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE trocar trocar_warnings benchmark::benchmark ${ARG_LIBS})
  if(TROCAR_BUILD_TESTS)
    add_test(NAME ${name}_smoke COMMAND ${name} --benchmark_min_time=0.001)
    set_tests_properties(${name}_smoke PROPERTIES LABELS "bench" TIMEOUT 300)
  endif()
endfunction()
