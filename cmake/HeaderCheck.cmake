# Compile every public header alone in its own translation unit, against only the target it
# belongs to: a header that forgets an include, or uses OpenCV/Ceres outside its component,
# fails to build. Headers needing OpenCV live in trocar/opencv/ or end in _opencv.hpp; headers
# needing Ceres end in _ceres.hpp.
file(GLOB_RECURSE _trocar_headers CONFIGURE_DEPENDS RELATIVE ${PROJECT_SOURCE_DIR}/include
     ${PROJECT_SOURCE_DIR}/include/trocar/*.hpp)
set(_core_srcs)
set(_opencv_srcs)
set(_ceres_srcs)
foreach(_h IN LISTS _trocar_headers)
  string(REPLACE "/" "__" _stem "${_h}")
  string(REPLACE ".hpp" ".cpp" _stem "${_stem}")
  set(_src ${PROJECT_BINARY_DIR}/header_check/${_stem})
  file(CONFIGURE OUTPUT ${_src} CONTENT "#include <${_h}>\n#include <${_h}>  // include guard\n")
  if(_h MATCHES "trocar/opencv/" OR _h MATCHES "_opencv\\.hpp$")
    list(APPEND _opencv_srcs ${_src})
  elseif(_h MATCHES "_ceres\\.hpp$")
    list(APPEND _ceres_srcs ${_src})
  else()
    list(APPEND _core_srcs ${_src})
  endif()
endforeach()

add_library(trocar_header_check_core OBJECT ${_core_srcs})
target_link_libraries(trocar_header_check_core PRIVATE trocar trocar_warnings)
if(_opencv_srcs)
  if(NOT TARGET trocar_opencv)
    message(FATAL_ERROR "OpenCV headers present but OpenCV was not found")
  endif()
  add_library(trocar_header_check_opencv OBJECT ${_opencv_srcs})
  target_link_libraries(trocar_header_check_opencv PRIVATE trocar_opencv trocar_warnings)
endif()
if(_ceres_srcs)
  add_library(trocar_header_check_ceres OBJECT ${_ceres_srcs})
  target_link_libraries(trocar_header_check_ceres PRIVATE trocar_ceres trocar_warnings)
endif()

# Each TU is compiled at -O2 (the last -O wins), the level of scripts/header_times.sh, through
# scripts/cpucc.sh, which logs its CPU seconds: the package_header_times test prints that log, so
# the cost of every header alone is measured by the build that checks it, not by a second compile.
set(TROCAR_HEADER_TIMES_LOG ${PROJECT_BINARY_DIR}/header_check/cpu_seconds.log)
# A user's own launcher (ccache, ...) runs inside ours; an empty one must not become an argument.
set(_trocar_header_launcher "${PROJECT_SOURCE_DIR}/scripts/cpucc.sh" --log "${TROCAR_HEADER_TIMES_LOG}")
if(CMAKE_CXX_COMPILER_LAUNCHER)
  list(APPEND _trocar_header_launcher ${CMAKE_CXX_COMPILER_LAUNCHER})
endif()
foreach(_t trocar_header_check_core trocar_header_check_opencv trocar_header_check_ceres)
  if(TARGET ${_t})
    target_compile_options(${_t} PRIVATE -O2)
    set_target_properties(${_t} PROPERTIES CXX_COMPILER_LAUNCHER "${_trocar_header_launcher}")
  endif()
endforeach()
