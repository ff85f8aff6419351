trocar_add_example(laser_steering SOURCES main.cpp LIBS trocar_opencv)
