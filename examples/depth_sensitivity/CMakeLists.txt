trocar_add_example(depth_sensitivity SOURCES main.cpp LIBS trocar_opencv)
