ragruss_add_module(checkpoint TORCH PCH
  DEPS ragruss::core nlohmann_json::nlohmann_json
  PRIVATE_DEPS ZLIB::ZLIB)
