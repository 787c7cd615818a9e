ragruss_add_benchmark(bench_llm SOURCES bench_llm.cpp DEPS ragruss::llm)
