ragruss_add_test(train_test SOURCES train_test.cpp DEPS ragruss::train)
ragruss_add_test(train_backend_test SOURCES backend_test.cpp DEPS ragruss::train)
