if(TARGET ragruss_phantom)
  ragruss_add_benchmark(bench_dataset SOURCES bench_pipeline.cpp
    DEPS ragruss::dataset ragruss::demo ragruss::phantom ragruss::workflow)
endif()
