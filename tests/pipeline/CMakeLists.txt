ragruss_add_test(pipeline_e2e_test SOURCES pipeline_e2e_test.cpp DEPS ragruss::core nlohmann_json::nlohmann_json
  LABELS slow TIMEOUT 900)
add_dependencies(pipeline_e2e_test ragruss)
