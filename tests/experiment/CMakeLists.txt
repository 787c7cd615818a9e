ragruss_add_test(experiment_test SOURCES experiment_test.cpp runner_test.cpp DEPS ragruss::experiment)
ragruss_add_test(experiment_e2e_test SOURCES experiment_e2e_test.cpp DEPS ragruss::experiment nlohmann_json::nlohmann_json
  LABELS slow TIMEOUT 600)
add_dependencies(experiment_e2e_test ragruss)
