if(TARGET trocar_opencv AND TARGET trocar_ceres)
  trocar_add_benchmark(bench_calib SOURCES bench_calib.cpp LIBS trocar_opencv trocar_ceres)
endif()
