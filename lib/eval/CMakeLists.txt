# Closed-loop evaluation (DESIGN section 9): the examination loop over the simulator, policies,
# metrics and the `ragruss evaluate` step. Torch-free: model policies plug in through a factory.
ragruss_add_module(eval
  DEPS ragruss::core ragruss::workflow ragruss::volume ragruss::sim ragruss::demo Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE_DEPS ${OpenCV_LIBS})
target_include_directories(ragruss_eval PRIVATE ${OpenCV_INCLUDE_DIRS})
