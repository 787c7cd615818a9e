ragruss_add_test(rag_test SOURCES retriever_test.cpp steps_test.cpp cross_validate_test.cpp DEPS ragruss::rag)
ragruss_add_test(rag_database_test SOURCES database_test.cpp DEPS ragruss::rag)
