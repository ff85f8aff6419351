trocar_add_benchmark(bench_markers SOURCES bench_markers.cpp LIBS trocar_opencv)
target_include_directories(bench_markers PRIVATE ${PROJECT_SOURCE_DIR}/tests/markers)
