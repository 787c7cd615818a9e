ragruss_add_module(train TORCH PCH DEPS ragruss::core ragruss::compat nlohmann_json::nlohmann_json)
