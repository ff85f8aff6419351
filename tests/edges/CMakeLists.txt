trocar_add_test(test_edges LABELS edges SOURCES test_ellipse.cpp test_edges.cpp test_led_stage.cpp LIBS trocar_opencv)
# Under the sanitizers the statistical loops run with fewer trials (the 10 % KCR window is then
# checked only in the release build).
if(TROCAR_SANITIZE)
  target_compile_definitions(test_edges PRIVATE TROCAR_EDGES_TRIALS=120)
endif()
