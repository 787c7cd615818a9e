ragruss_add_module(vision TORCH PCH
  DEPS ragruss::core ragruss::checkpoint ragruss::compat nlohmann_json::nlohmann_json
  PRIVATE_DEPS opencv_core opencv_imgcodecs)
