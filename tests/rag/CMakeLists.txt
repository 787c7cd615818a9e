ragruss_add_test(rag_test SOURCES retriever_test.cpp DEPS ragruss::rag)
