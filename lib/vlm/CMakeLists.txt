ragruss_add_module(vlm TORCH PCH
  DEPS ragruss::core ragruss::workflow ragruss::dataset ragruss::checkpoint ragruss::train ragruss::llm
       ragruss::features ragruss::rag nlohmann_json::nlohmann_json)
