ragruss_add_module(h5
  DEPS ragruss::core ragruss_hdf5
  PRIVATE_DEPS ZLIB::ZLIB)
