ragruss_add_test(vlm_test SOURCES vlm_test.cpp fixture.cpp
  DEPS ragruss::vlm ragruss::dataset ragruss::demo ragruss::h5 ragruss::llm ragruss::workflow)
ragruss_add_test(vlm_e2e_test SOURCES vlm_e2e_test.cpp DEPS ragruss::core ragruss::workflow LABELS slow TIMEOUT 900)
ragruss_add_test(paper_path_test SOURCES paper_path_test.cpp fixture.cpp
  DEPS ragruss::vlm ragruss::features ragruss::vision ragruss::dataset ragruss::demo ragruss::h5 ragruss::llm ragruss::workflow)
