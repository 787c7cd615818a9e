ragruss_add_test(bundle_test SOURCES bundle_test.cpp export_lock_test.cpp ../vlm/fixture.cpp ../eval/fixture.cpp
  DEPS ragruss::bundle ragruss::eval ragruss::phantom ragruss::volume ragruss::vlm ragruss::rag ragruss::vision ragruss::features ragruss::checkpoint ragruss::dataset
       ragruss::demo ragruss::llm ragruss::train ragruss::workflow)
