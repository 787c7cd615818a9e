// Dataset recipes (datasets/*.yaml): load_recipe and the check against the shipped workflow.
#include "fuzz_support.h"
#include "ragruss/dataset/recipe.h"
#include "ragruss/workflow/workflow.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const ragruss::workflow::Workflow wf = ragruss::workflow::Workflow::load_default();
  const auto path = ragruss::fuzz::write_input(data, size, "recipe.yaml");
  ragruss::fuzz::expect_clean([&] { ragruss::dataset::load_recipe(path).check_against(wf, path.string()); });
  return 0;
}
