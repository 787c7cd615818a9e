ragruss_add_module(rag TORCH PCH
  DEPS ragruss::core ragruss::workflow ragruss::train ragruss::checkpoint ragruss::h5 ragruss::dataset
       ragruss::features ragruss::eval nlohmann_json::nlohmann_json Eigen3::Eigen)
