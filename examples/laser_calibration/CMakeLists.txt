trocar_add_example(laser_calibration SOURCES main.cpp LIBS trocar_opencv)
