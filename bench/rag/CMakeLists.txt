ragruss_add_benchmark(bench_retriever SOURCES bench_retriever.cpp DEPS ragruss::rag)
