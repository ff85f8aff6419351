# Helpers for trocar's own tests, examples and benchmarks (not installed).

add_library(trocar_warnings INTERFACE)
target_compile_options(trocar_warnings INTERFACE -Wall -Wextra -Wpedantic)

if(TROCAR_BUILD_TESTS)
  find_package(GTest REQUIRED)
  add_library(trocar_test_support OBJECT ${PROJECT_SOURCE_DIR}/tests/support/alloc_counter.cpp)
  target_include_directories(trocar_test_support PUBLIC ${PROJECT_SOURCE_DIR}/tests/support)
  target_link_libraries(trocar_test_support PUBLIC trocar trocar_warnings GTest::gtest GTest::gtest_main)
endif()

# trocar_add_test(<name> LABELS <label>... SOURCES <src>... [LIBS <lib>...] [TIMEOUT <s>])
# One executable per module keeps the compile count small on two cores.
function(trocar_add_test name)
  cmake_parse_arguments(ARG "" "TIMEOUT" "LABELS;SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  # An object library, so that its operator new replacement is always linked in.
  target_link_libraries(${name} PRIVATE trocar_test_support GTest::gtest GTest::gtest_main trocar trocar_warnings ${ARG_LIBS})
  add_test(NAME ${name} COMMAND ${name} --gtest_color=no)
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 600)
  endif()
  set_tests_properties(${name} PROPERTIES LABELS "${ARG_LABELS}" TIMEOUT ${ARG_TIMEOUT}
                                          WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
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
