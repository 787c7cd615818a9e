ragruss_add_benchmark(bench_vlm SOURCES bench_vlm.cpp DEPS ragruss::vlm ragruss::llm)
