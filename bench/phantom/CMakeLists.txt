ragruss_add_benchmark(bench_phantom SOURCES bench_phantom.cpp DEPS ragruss::phantom)
