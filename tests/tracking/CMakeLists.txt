trocar_add_module_test(test_tracking LABELS tracking SOURCES test_tracker.cpp test_holder.cpp LIBS trocar_opencv
                       COST 12)
