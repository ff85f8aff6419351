trocar_add_test(test_geometry LABELS geometry SOURCES test_line.cpp test_cross_ratio.cpp test_interaction.cpp
                test_surface_leds.cpp)
