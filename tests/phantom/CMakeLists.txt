ragruss_add_test(phantom_test
  SOURCES options_test.cpp sampling_test.cpp determinism_test.cpp cues_test.cpp cli_test.cpp fixture.cpp
  DEPS ragruss::phantom ragruss::sim ragruss::volume ragruss::workflow opencv_core opencv_imgproc)
