file(GLOB _servo_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
trocar_add_test(test_servo LABELS servo SOURCES ${_servo_sources} LIBS trocar_opencv)
