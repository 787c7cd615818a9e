ragruss_add_test(sim_test SOURCES probe_test.cpp slicer_test.cpp DEPS ragruss::sim)
