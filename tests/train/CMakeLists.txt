ragruss_add_test(train_test SOURCES train_test.cpp DEPS ragruss::train)
