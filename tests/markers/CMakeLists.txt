trocar_add_test(test_markers LABELS markers SOURCES test_blink_filter.cpp test_detector.cpp test_sim.cpp LIBS trocar_opencv)
if(TROCAR_SANITIZE)
  target_compile_definitions(test_markers PRIVATE TROCAR_MARKERS_SANITIZED=1)
endif()
