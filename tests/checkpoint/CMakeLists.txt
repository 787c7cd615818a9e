ragruss_add_test(checkpoint_test
  SOURCES safetensors_test.cpp hf_folder_test.cpp load_test.cpp torch_zip_test.cpp
  DEPS ragruss::checkpoint)
