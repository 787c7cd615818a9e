ragruss_add_test(demo_test SOURCES stages_test.cpp frames_test.cpp DEPS ragruss::demo ragruss::h5 ragruss::workflow)
ragruss_add_test(demo_expert_test SOURCES expert_test.cpp DEPS ragruss::demo ragruss::workflow ragruss::volume)
