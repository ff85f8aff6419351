trocar_add_benchmark(bench_gaze SOURCES bench_gaze.cpp)
