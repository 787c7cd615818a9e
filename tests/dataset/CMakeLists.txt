ragruss_add_test(dataset_test SOURCES index_test.cpp conversations_test.cpp DEPS ragruss::dataset ragruss::workflow)
# End to end over fast-preset phantoms (needs the phantom module).
if(TARGET ragruss_phantom)
  ragruss_add_test(dataset_pipeline_test SOURCES pipeline_test.cpp
    DEPS ragruss::dataset ragruss::demo ragruss::h5 ragruss::phantom ragruss::workflow ragruss::volume)
endif()
# Through the ragruss binary (run via ctest, which points RAGRUSS_BINARY at it).
ragruss_add_test(dataset_cli_test SOURCES cli_test.cpp DEPS ragruss::core)
