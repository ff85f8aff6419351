trocar_add_example(marker_detection SOURCES main.cpp LIBS trocar_opencv)
