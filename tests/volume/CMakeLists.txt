ragruss_add_test(volume_test
  SOURCES geometry_test.cpp metaimage_test.cpp nrrd_test.cpp hdf5_test.cpp fuzz_test.cpp subject_test.cpp
          interop_test.cpp
  DEPS ragruss::volume ZLIB::ZLIB ragruss_hdf5)
