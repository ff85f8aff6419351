trocar_add_benchmark(bench_ellipse SOURCES bench_ellipse.cpp LIBS trocar_opencv)
# Shares the scene helpers (points on arcs, rendered LED fields, blob labelling) with the tests.
target_include_directories(bench_ellipse PRIVATE ${PROJECT_SOURCE_DIR}/tests/edges)
