trocar_add_benchmark(bench_sim SOURCES bench_sim.cpp)
