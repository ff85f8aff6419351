file(GLOB _gaze_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
trocar_add_module_test(test_gaze LABELS gaze SOURCES ${_gaze_sources} COST 3)
