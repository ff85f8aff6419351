trocar_add_test(test_markers LABELS markers SOURCES test_blink_filter.cpp test_combing.cpp test_detector.cpp test_field_motion.cpp
                test_safety.cpp test_saturation.cpp test_sim.cpp
                test_real_scenes.cpp LIBS trocar_opencv opencv_video)
if(TROCAR_SANITIZE)
  target_compile_definitions(test_markers PRIVATE TROCAR_MARKERS_SANITIZED=1)
endif()

# libFuzzer target for the detector (fuzz/): built directly when the compiler is Clang, else
# compiled by a separate clang++ inside a CTest script when clang++ exists. A short run either way.
if(NOT TROCAR_SANITIZE)
  get_target_property(_eigen_inc Eigen3::Eigen INTERFACE_INCLUDE_DIRECTORIES)
  list(GET _eigen_inc 0 _eigen_inc)
  # A clang without the sanitizer runtimes (compiler-rt) cannot link a fuzzer: probe once at
  # configure time and leave the test out, with a message, rather than fail it.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    set(_fuzz_cxx ${CMAKE_CXX_COMPILER})
  else()
    find_program(TROCAR_CLANGXX NAMES clang++ clang++-19 clang++-18 clang++-17 clang++-16 clang++-15 clang++-14)
    set(_fuzz_cxx ${TROCAR_CLANGXX})
  endif()
  if(_fuzz_cxx AND NOT DEFINED TROCAR_FUZZ_WORKS)
    set(_probe ${CMAKE_CURRENT_BINARY_DIR}/fuzz_probe)
    file(WRITE ${_probe}.cpp "#include <cstddef>\n#include <cstdint>\n"
                             "extern \"C\" int LLVMFuzzerTestOneInput(const std::uint8_t*, std::size_t) { return 0; }\n")
    execute_process(COMMAND ${_fuzz_cxx} -fsanitize=fuzzer,address,undefined ${_probe}.cpp -o ${_probe}
                    RESULT_VARIABLE _rc OUTPUT_QUIET ERROR_QUIET)
    if(_rc EQUAL 0)
      set(TROCAR_FUZZ_WORKS ON CACHE INTERNAL "clang can link a libFuzzer target")
    else()
      set(TROCAR_FUZZ_WORKS OFF CACHE INTERNAL "clang can link a libFuzzer target")
    endif()
  endif()
  if(NOT _fuzz_cxx)
    message(STATUS "trocar: no clang++, markers_fuzz is not built")
  elseif(NOT TROCAR_FUZZ_WORKS)
    message(STATUS "trocar: ${_fuzz_cxx} cannot link -fsanitize=fuzzer (no compiler-rt?), markers_fuzz is not built")
  elseif(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    add_executable(fuzz_markers ${PROJECT_SOURCE_DIR}/fuzz/fuzz_markers.cpp)
    target_compile_options(fuzz_markers PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(fuzz_markers PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(fuzz_markers PRIVATE trocar)
    add_test(NAME markers_fuzz COMMAND fuzz_markers -runs=6000 -max_len=4096 -seed=1)
  else()
    add_test(NAME markers_fuzz
             COMMAND ${CMAKE_COMMAND} -DCLANGXX=${_fuzz_cxx} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                     -DEIGEN_DIR=${_eigen_inc} -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR} -DRUNS=6000
                     -P ${PROJECT_SOURCE_DIR}/fuzz/run_fuzz.cmake)
  endif()
  if(TEST markers_fuzz)
    set_tests_properties(markers_fuzz PROPERTIES LABELS "markers" TIMEOUT 600)
  endif()
endif()
# Run times in seconds (release; 80 s under the sanitizers), for ctest -j to start these first.
set_tests_properties(test_markers PROPERTIES COST 40)
if(TEST markers_fuzz)
  set_tests_properties(markers_fuzz PROPERTIES COST 42)
endif()
