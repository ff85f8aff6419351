trocar_add_example(quickstart SOURCES main.cpp LIBS trocar_opencv)
