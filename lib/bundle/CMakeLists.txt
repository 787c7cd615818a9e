ragruss_add_module(bundle TORCH PCH
  DEPS ragruss::core ragruss::workflow ragruss::dataset ragruss::checkpoint ragruss::vision ragruss::features
       ragruss::rag ragruss::llm ragruss::vlm ragruss::eval nlohmann_json::nlohmann_json
  PRIVATE_DEPS ragruss::h5)
target_link_libraries(ragruss_bundle PRIVATE ${OpenCV_LIBS})
target_include_directories(ragruss_bundle PRIVATE ${OpenCV_INCLUDE_DIRS})
