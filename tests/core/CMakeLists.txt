ragruss_add_test(core_test SOURCES config_test.cpp fileio_test.cpp rng_test.cpp manifest_test.cpp bounded_io_test.cpp
  hostile_env_test.cpp
  DEPS ragruss::core)
