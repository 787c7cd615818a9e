ragruss_add_test(workflow_test SOURCES workflow_test.cpp DEPS ragruss::workflow)
