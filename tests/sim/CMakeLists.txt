trocar_add_test(test_sim LABELS sim SOURCES test_endoscope.cpp test_devices.cpp test_rcm_robot.cpp test_mirror.cpp
                test_second_half.cpp
                test_eye_tracker.cpp)
