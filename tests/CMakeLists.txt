# One test executable per module (tests/<module>/CMakeLists.txt), labelled with the module name.
# Under the sanitizer build, long randomised tests run fewer trials (TROCAR_SANITIZE in the code).
if(TROCAR_SANITIZE)
  add_compile_definitions(TROCAR_SANITIZE=1)
endif()
set(TROCAR_TEST_MODULES core sim markers edges geometry servo tracking steering calib gaze)
foreach(_m IN LISTS TROCAR_TEST_MODULES)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${_m}/CMakeLists.txt)
    add_subdirectory(${_m})
  endif()
endforeach()

# ---- package tests (label package) -------------------------------------------------------------
# Install into a temporary prefix, then build tests/consumer with find_package: once with the
# core alone, once with both components.
if(NOT TROCAR_SANITIZE)
  foreach(_variant core full)
    add_test(NAME package_consumer_${_variant}
             COMMAND ${CMAKE_COMMAND}
                     -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                     -DBUILD_DIR=${PROJECT_BINARY_DIR}
                     -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/package_${_variant}
                     -DVARIANT=${_variant}
                     -DGENERATOR=${CMAKE_GENERATOR}
                     -DCXX_COMPILER=${CMAKE_CXX_COMPILER}
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer.cmake)
    set_tests_properties(package_consumer_${_variant} PROPERTIES LABELS "package" TIMEOUT 600)
  endforeach()
  set_tests_properties(package_consumer_full PROPERTIES DEPENDS package_consumer_core)
  # Seconds on the release build, for ctest -j to start the long tests first (see COST in
  # cmake/TrocarDev.cmake).
  set_tests_properties(package_consumer_core PROPERTIES COST 9)
  set_tests_properties(package_consumer_full PROPERTIES COST 20)

  # Compile cost of each public header alone (CPU seconds at -O2); prints, asserts nothing. With
  # the header check on, its build has measured every header already (cmake/HeaderCheck.cmake):
  # the test prints that log instead of compiling all the headers a second time.
  if(TROCAR_HEADER_CHECK)
    add_test(NAME package_header_times
             COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/header_times.sh
                     --from-log ${PROJECT_BINARY_DIR}/header_check/cpu_seconds.log)
  else()
    get_target_property(_eigen_inc Eigen3::Eigen INTERFACE_INCLUDE_DIRECTORIES)
    set(_ht_includes)
    foreach(_d IN LISTS _eigen_inc)
      list(APPEND _ht_includes -I${_d})
    endforeach()
    add_test(NAME package_header_times
             COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/header_times.sh --cxx ${CMAKE_CXX_COMPILER}
                     ${_ht_includes})
  endif()
  set_tests_properties(package_header_times PROPERTIES LABELS "package" TIMEOUT 900)

  add_test(NAME package_layering
           COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                   -DOUTPUT=${CMAKE_CURRENT_BINARY_DIR}/include_graph.dot
                   -P ${PROJECT_SOURCE_DIR}/cmake/CheckLayers.cmake)
  set_tests_properties(package_layering PROPERTIES LABELS "package")

  # docs/papers.md lists every equation, figure and table a header cites, in the one citation form;
  # the self-test feeds the check a fixture with one wrong citation per line.
  add_test(NAME package_papers
           COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -P ${PROJECT_SOURCE_DIR}/cmake/CheckPapers.cmake)
  add_test(NAME package_papers_selftest
           COMMAND ${CMAKE_COMMAND} -DFIXTURE=${CMAKE_CURRENT_SOURCE_DIR}/papers/fixture
                   -DCHECK=${PROJECT_SOURCE_DIR}/cmake/CheckPapers.cmake
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/papers/selftest.cmake)
  set_tests_properties(package_papers package_papers_selftest PROPERTIES LABELS "package")

  find_program(TROCAR_DOXYGEN doxygen)
  if(TROCAR_DOXYGEN)
    add_test(NAME package_doxygen COMMAND ${TROCAR_DOXYGEN} ${PROJECT_SOURCE_DIR}/docs/Doxyfile
             WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
    set_tests_properties(package_doxygen PROPERTIES LABELS "package" TIMEOUT 300
                         ENVIRONMENT "TROCAR_DOXYGEN_OUT=${CMAKE_CURRENT_BINARY_DIR}/doxygen")
  endif()
endif()
