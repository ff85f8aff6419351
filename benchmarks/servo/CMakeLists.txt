trocar_add_benchmark(bench_servo SOURCES bench_servo.cpp LIBS trocar_opencv)
