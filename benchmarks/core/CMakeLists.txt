trocar_add_benchmark(bench_core SOURCES bench_core.cpp LIBS trocar_opencv)
