# All statistical tests run with 500 trials in every build (also under the sanitizers, where the
# whole executable takes seconds); the trial count is a compile definition for local experiments.
trocar_add_test(test_edges LABELS edges SOURCES test_ellipse.cpp test_edges.cpp test_led_stage.cpp
                test_led_pipeline.cpp LIBS trocar_opencv)
set_tests_properties(test_edges PROPERTIES COST 7)
