trocar_add_test(test_core LABELS core SOURCES test_result.cpp test_image.cpp test_ring_buffer.cpp
                test_lie.cpp test_concepts.cpp test_random.cpp test_ransac.cpp test_command.cpp)
# Jets through trocar's own Lie code: its own small executable, so the core tests need no Ceres.
if(TARGET trocar_ceres)
  trocar_add_test(test_core_ceres LABELS core SOURCES test_lie_ceres.cpp LIBS trocar_ceres)
endif()
