ragruss_add_test(eval_test
  SOURCES metrics_test.cpp closed_loop_test.cpp evaluate_test.cpp topk_test.cpp fixture.cpp
  DEPS ragruss::eval ragruss::phantom ragruss::demo ragruss::volume ragruss::workflow)
