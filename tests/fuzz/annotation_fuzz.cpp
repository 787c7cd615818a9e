// A subject's annotation.yaml (written by hand by real users): read_annotation against the shipped
// workflow.
#include "fuzz_support.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const ragruss::workflow::Workflow wf = ragruss::workflow::Workflow::load_default();
  const auto path = ragruss::fuzz::write_input(data, size, "annotation.yaml");
  ragruss::fuzz::expect_clean([&] { ragruss::volume::read_annotation(path, wf); });
  return 0;
}
