trocar_add_test(test_core LABELS core SOURCES test_result.cpp test_image.cpp test_ring_buffer.cpp
                test_lie.cpp test_concepts.cpp test_command.cpp)
