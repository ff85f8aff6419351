# Installs trocar from BUILD_DIR into a fresh prefix under WORK_DIR, then configures, builds and
# runs the consumer project against it (VARIANT core: no components; full: opencv + ceres).
file(REMOVE_RECURSE ${WORK_DIR})
set(_prefix ${WORK_DIR}/prefix)
function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "command failed (${rc}): ${ARGN}\n${out}\n${err}")
  endif()
  message(STATUS "${out}")
endfunction()

run(${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${_prefix})
foreach(_f include/trocar/trocar.hpp include/trocar/hw/concepts.hpp share/cmake/trocar/trocarConfig.cmake
           share/cmake/trocar/trocarConfigVersion.cmake)
  if(NOT EXISTS ${_prefix}/${_f})
    message(FATAL_ERROR "install did not write ${_f}")
  endif()
endforeach()

if(VARIANT STREQUAL "full")
  set(_with ON)
else()
  set(_with OFF)
endif()
run(${CMAKE_COMMAND} -S ${SOURCE_DIR}/tests/consumer -B ${WORK_DIR}/build -G ${GENERATOR}
    -DCMAKE_CXX_COMPILER=${CXX_COMPILER} -DCMAKE_PREFIX_PATH=${_prefix} -DWITH_COMPONENTS=${_with}
    -DCMAKE_BUILD_TYPE=Release)
run(${CMAKE_COMMAND} --build ${WORK_DIR}/build)
run(${WORK_DIR}/build/consumer_core)
if(_with)
  run(${WORK_DIR}/build/consumer_full)
endif()
