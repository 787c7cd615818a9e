ragruss_add_test(features_test SOURCES features_test.cpp DEPS ragruss::features)
