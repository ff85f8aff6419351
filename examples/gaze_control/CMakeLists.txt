trocar_add_example(gaze_control SOURCES main.cpp LIBS trocar_opencv)
