trocar_add_example(instrument_tracking SOURCES main.cpp LIBS trocar_opencv)
