trocar_add_test(test_sim LABELS sim SOURCES test_endoscope.cpp)
