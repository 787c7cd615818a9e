ragruss_add_module(volume
  DEPS ragruss::core ragruss::workflow Eigen3::Eigen
  PRIVATE_DEPS ZLIB::ZLIB ragruss::h5)
