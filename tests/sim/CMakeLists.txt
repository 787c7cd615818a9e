ragruss_add_test(sim_test SOURCES probe_test.cpp slicer_test.cpp slice_test.cpp
  DEPS ragruss::sim ragruss::volume ragruss::workflow ${OpenCV_LIBS})
# slice_test runs `ragruss slice`.
add_dependencies(sim_test ragruss)
