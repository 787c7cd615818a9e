ragruss_add_test(vision_test SOURCES clip_vision_test.cpp preprocess_test.cpp
  DEPS ragruss::vision ragruss::checkpoint opencv_core opencv_imgcodecs)
ragruss_add_test(vision_cli_test SOURCES encode_cli_test.cpp
  DEPS ragruss::vision ragruss::checkpoint opencv_core opencv_imgcodecs)
add_dependencies(vision_cli_test ragruss)
