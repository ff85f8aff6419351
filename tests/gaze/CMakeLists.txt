file(GLOB _gaze_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
trocar_add_module_test(test_gaze LABELS gaze SOURCES ${_gaze_sources} LIBS trocar_opencv COST 3)
# zlib reads the ground-truth disparities of the Middlebury pair in test_stereo.cpp (skipped without).
find_package(ZLIB QUIET)
if(ZLIB_FOUND)
  target_link_libraries(test_gaze PRIVATE ZLIB::ZLIB)
  target_compile_definitions(test_gaze PRIVATE TROCAR_TEST_HAVE_ZLIB=1)
endif()
