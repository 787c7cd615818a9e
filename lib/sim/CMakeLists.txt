ragruss_add_module(sim DEPS ragruss::core ragruss::volume Eigen3::Eigen PRIVATE_DEPS opencv_core opencv_imgcodecs)
