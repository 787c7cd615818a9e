ragruss_add_test(experiment_test SOURCES experiment_test.cpp runner_test.cpp DEPS ragruss::experiment)
ragruss_add_test(experiment_e2e_test SOURCES experiment_e2e_test.cpp DEPS ragruss::experiment nlohmann_json::nlohmann_json
  LABELS slow TIMEOUT 600)
add_dependencies(experiment_e2e_test ragruss)
# SIGKILLs every long step of experiments/mini.yaml at seeded moments (see the file for the opt-in
# longer variants); 4.5 minutes on 2 cores at load average ~5 (2026-12-18).
ragruss_add_test(kill_anywhere_test SOURCES kill_anywhere_test.cpp DEPS ragruss::experiment nlohmann_json::nlohmann_json
  LABELS slow TIMEOUT 900)
add_dependencies(kill_anywhere_test ragruss)
