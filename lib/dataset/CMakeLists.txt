ragruss_add_module(dataset
  DEPS ragruss::core ragruss::workflow ragruss::demo
  PRIVATE_DEPS ragruss::h5 ragruss::sim)
