ragruss_add_test(cli_test SOURCES cli_test.cpp hostile_env_cli_test.cpp DEPS ragruss::core)
add_dependencies(cli_test ragruss)
