ragruss_add_test(experiment_test SOURCES experiment_test.cpp runner_test.cpp DEPS ragruss::experiment)
