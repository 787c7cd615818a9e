ragruss_add_module(rag TORCH PCH
  DEPS ragruss::core ragruss::workflow ragruss::train ragruss::checkpoint nlohmann_json::nlohmann_json)
