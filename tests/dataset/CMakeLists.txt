ragruss_add_test(dataset_test SOURCES index_test.cpp conversations_test.cpp DEPS ragruss::dataset ragruss::workflow)
