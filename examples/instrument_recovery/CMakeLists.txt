trocar_add_example(instrument_recovery SOURCES main.cpp LIBS trocar_opencv)
