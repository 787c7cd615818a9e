ragruss_add_module(features TORCH PCH
  DEPS ragruss::core ragruss::vision ragruss::demo ragruss::h5 ragruss::dataset ragruss::train ragruss::checkpoint)
