cmake_minimum_required(VERSION 3.22)
project(trocar VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Header-only C++20 vision and control for surgical robots")

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

set(TROCAR_IS_TOP_LEVEL OFF)
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(TROCAR_IS_TOP_LEVEL ON)
endif()

option(TROCAR_BUILD_TESTS "Build the trocar tests" ${TROCAR_IS_TOP_LEVEL})
option(TROCAR_BUILD_EXAMPLES "Build the trocar examples" ${TROCAR_IS_TOP_LEVEL})
option(TROCAR_BUILD_BENCHMARKS "Build the trocar benchmarks" ${TROCAR_IS_TOP_LEVEL})
option(TROCAR_HEADER_CHECK "Compile every public header alone" ${TROCAR_IS_TOP_LEVEL})

find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# trocar::trocar -- the algorithms; Eigen only.
add_library(trocar INTERFACE)
add_library(trocar::trocar ALIAS trocar)
target_compile_features(trocar INTERFACE cxx_std_20)
target_include_directories(trocar INTERFACE
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(trocar INTERFACE Eigen3::Eigen)
set_target_properties(trocar PROPERTIES EXPORT_NAME trocar)

# The optional components are only defined when their dependency is present, so a machine
# without OpenCV or Ceres can still build and install the core.
set(TROCAR_OPENCV_MODULES core imgproc calib3d)
find_package(OpenCV QUIET COMPONENTS ${TROCAR_OPENCV_MODULES} imgcodecs)
if(OpenCV_FOUND)
  add_library(trocar_opencv INTERFACE)
  add_library(trocar::opencv ALIAS trocar_opencv)
  target_link_libraries(trocar_opencv INTERFACE trocar opencv_core opencv_imgproc opencv_calib3d
                                                opencv_imgcodecs)
  set_target_properties(trocar_opencv PROPERTIES EXPORT_NAME opencv)
endif()

find_package(Ceres QUIET)
if(Ceres_FOUND)
  add_library(trocar_ceres INTERFACE)
  add_library(trocar::ceres ALIAS trocar_ceres)
  target_link_libraries(trocar_ceres INTERFACE trocar Ceres::ceres)
  set_target_properties(trocar_ceres PROPERTIES EXPORT_NAME ceres)
endif()

# ---- install -----------------------------------------------------------------------------------
set(TROCAR_CMAKE_DIR ${CMAKE_INSTALL_DATADIR}/cmake/trocar)
install(DIRECTORY include/trocar DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS trocar EXPORT trocarTargets)
install(EXPORT trocarTargets NAMESPACE trocar:: DESTINATION ${TROCAR_CMAKE_DIR})
if(TARGET trocar_opencv)
  install(TARGETS trocar_opencv EXPORT trocarOpenCVTargets)
  install(EXPORT trocarOpenCVTargets NAMESPACE trocar:: DESTINATION ${TROCAR_CMAKE_DIR})
endif()
if(TARGET trocar_ceres)
  install(TARGETS trocar_ceres EXPORT trocarCeresTargets)
  install(EXPORT trocarCeresTargets NAMESPACE trocar:: DESTINATION ${TROCAR_CMAKE_DIR})
endif()
configure_package_config_file(cmake/trocarConfig.cmake.in
  ${PROJECT_BINARY_DIR}/trocarConfig.cmake INSTALL_DESTINATION ${TROCAR_CMAKE_DIR})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/trocarConfigVersion.cmake
  COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
install(FILES ${PROJECT_BINARY_DIR}/trocarConfig.cmake ${PROJECT_BINARY_DIR}/trocarConfigVersion.cmake
        DESTINATION ${TROCAR_CMAKE_DIR})
install(FILES LICENSE README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})

# ---- development targets -----------------------------------------------------------------------
if(TROCAR_BUILD_TESTS OR TROCAR_BUILD_EXAMPLES OR TROCAR_BUILD_BENCHMARKS OR TROCAR_HEADER_CHECK)
  include(cmake/TrocarDev.cmake)
endif()
if(TROCAR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(TROCAR_HEADER_CHECK)
  include(cmake/HeaderCheck.cmake)
endif()
if(TROCAR_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(TROCAR_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
