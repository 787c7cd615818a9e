ragruss_add_test(rag_test SOURCES retriever_test.cpp steps_test.cpp DEPS ragruss::rag)
ragruss_add_test(rag_database_test SOURCES database_test.cpp DEPS ragruss::rag)
# White-box tests of the search kernels, which are internal to lib/rag.
target_include_directories(rag_database_test PRIVATE ${PROJECT_SOURCE_DIR}/lib/rag/src)
