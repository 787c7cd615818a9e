ragruss_add_benchmark(bench_vit SOURCES bench_vit.cpp DEPS ragruss::vision)
