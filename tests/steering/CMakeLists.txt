trocar_add_module_test(test_steering LABELS steering
                       SOURCES test_fundamental.cpp test_steer.cpp test_loop.cpp
                       LIBS trocar_opencv
                       COST 2)
