trocar_add_example(stability_map SOURCES main.cpp LIBS trocar_opencv)
