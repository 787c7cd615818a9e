ragruss_add_benchmark(bench_volume_io SOURCES bench_volume_io.cpp DEPS ragruss::volume)
