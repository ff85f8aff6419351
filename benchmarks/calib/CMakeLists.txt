if(TARGET trocar_opencv AND TARGET trocar_ceres)
  trocar_add_benchmark(bench_calib SOURCES bench_calib.cpp LIBS trocar_opencv trocar_ceres)
  # Study programs, not run by CI, so not in `all` (they are Ceres-heavy translation units):
  # `cmake --build --preset release --target trocar_studies` builds them.
  # Accuracy medians over seeded trials beside OpenCV (and ViSP when found): docs/calib.md's table.
  add_executable(calib_accuracy EXCLUDE_FROM_ALL calib_accuracy.cpp)
  target_link_libraries(calib_accuracy PRIVATE trocar_warnings trocar_opencv trocar_ceres)
  # The study behind docs/calib.md's many-station translation result.
  add_executable(calib_eiv_study EXCLUDE_FROM_ALL calib_eiv_study.cpp)
  target_link_libraries(calib_eiv_study PRIVATE trocar_warnings trocar_ceres)
  if(NOT TARGET trocar_studies)
    add_custom_target(trocar_studies)
  endif()
  add_dependencies(trocar_studies calib_accuracy calib_eiv_study)

  # Optional ViSP comparison (vpHandEyeCalibration, visp_vision); CI does not install ViSP. Debian's
  # libvisp-vision-dev ships no CMake config (that is in the much larger libvisp-dev), so the
  # library is also looked up directly.
  find_package(VISP QUIET COMPONENTS visp_vision)
  if(VISP_FOUND)
    set(_trocar_visp_libs ${VISP_LIBRARIES})
    set(_trocar_visp_inc ${VISP_INCLUDE_DIRS})
  else()
    find_path(TROCAR_VISP_INCLUDE_DIR visp3/vision/vpHandEyeCalibration.h PATH_SUFFIXES x86_64-linux-gnu)
    find_library(TROCAR_VISP_VISION_LIB visp_vision)
    find_library(TROCAR_VISP_CORE_LIB visp_core)
    if(TROCAR_VISP_INCLUDE_DIR AND TROCAR_VISP_VISION_LIB AND TROCAR_VISP_CORE_LIB)
      set(_trocar_visp_libs ${TROCAR_VISP_VISION_LIB} ${TROCAR_VISP_CORE_LIB})
      set(_trocar_visp_inc ${TROCAR_VISP_INCLUDE_DIR})
    endif()
  endif()
  if(_trocar_visp_libs)
    message(STATUS "trocar: ViSP found, bench_calib and calib_accuracy compare with vpHandEyeCalibration")
    # ViSP 3.5's headers are not valid C++20 (template-id constructors): a C++17 wrapper library.
    add_library(trocar_visp_ref STATIC visp_ref.cpp)
    set_target_properties(trocar_visp_ref PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON)
    target_include_directories(trocar_visp_ref SYSTEM PRIVATE ${_trocar_visp_inc})
    target_link_libraries(trocar_visp_ref PRIVATE ${_trocar_visp_libs})
    foreach(_t bench_calib calib_accuracy)
      target_compile_definitions(${_t} PRIVATE TROCAR_HAVE_VISP=1)
      target_link_libraries(${_t} PRIVATE trocar_visp_ref)
    endforeach()
  endif()
endif()
