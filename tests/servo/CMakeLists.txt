file(GLOB _servo_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
trocar_add_test(test_servo LABELS servo SOURCES ${_servo_sources} LIBS trocar_opencv)
# mat2() is defined in both test_identification.cpp and test_laws.cpp: not one translation unit.
set_source_files_properties(test_laws.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
set_tests_properties(test_servo PROPERTIES COST 9)
