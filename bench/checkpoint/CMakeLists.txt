ragruss_add_benchmark(bench_safetensors SOURCES bench_safetensors.cpp DEPS ragruss::checkpoint)
