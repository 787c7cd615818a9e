// Workflow files (configs/workflow/*.yaml): Workflow::load and the per-stage queries on success.
#include "fuzz_support.h"
#include "ragruss/workflow/workflow.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = ragruss::fuzz::write_input(data, size, "workflow.yaml");
  ragruss::fuzz::expect_clean([&] {
    const auto wf = ragruss::workflow::Workflow::load(path);
    for (int s = 0; s <= wf.stage_count(); ++s) wf.embedding(s);
    for (int s = 1; s <= wf.stage_count(); ++s) wf.next_api(s);
    wf.stage_list();
  });
  return 0;
}
