ragruss_add_module(dataset
  DEPS ragruss::core ragruss::workflow ragruss::demo
  PRIVATE_DEPS ragruss::h5 ${OpenCV_LIBS})
target_include_directories(ragruss_dataset PRIVATE ${OpenCV_INCLUDE_DIRS})
