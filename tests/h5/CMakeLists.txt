ragruss_add_test(h5_test SOURCES h5_test.cpp DEPS ragruss::h5)
