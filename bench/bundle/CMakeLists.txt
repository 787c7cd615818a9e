ragruss_add_benchmark(bench_ask SOURCES bench_ask.cpp DEPS ragruss::bundle)
