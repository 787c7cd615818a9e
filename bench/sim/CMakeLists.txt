ragruss_add_benchmark(bench_slicer SOURCES bench_slicer.cpp DEPS ragruss::sim ragruss::core)
