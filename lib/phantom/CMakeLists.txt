ragruss_add_module(phantom
  DEPS ragruss::core ragruss::volume ragruss::sim ragruss::workflow Eigen3::Eigen nlohmann_json::nlohmann_json)
