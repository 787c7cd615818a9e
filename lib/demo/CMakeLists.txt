ragruss_add_module(demo
  DEPS ragruss::core ragruss::workflow ragruss::volume ragruss::sim Eigen3::Eigen
  PRIVATE_DEPS ragruss::h5 ZLIB::ZLIB ${OpenCV_LIBS})
target_include_directories(ragruss_demo PRIVATE ${OpenCV_INCLUDE_DIRS})
