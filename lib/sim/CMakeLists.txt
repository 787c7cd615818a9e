ragruss_add_module(sim DEPS ragruss::core ragruss::volume Eigen3::Eigen)
