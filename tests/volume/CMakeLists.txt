ragruss_add_test(volume_test
  SOURCES geometry_test.cpp metaimage_test.cpp subject_test.cpp
  DEPS ragruss::volume ZLIB::ZLIB)
