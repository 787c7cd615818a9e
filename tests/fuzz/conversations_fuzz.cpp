// Dataset B / C conversation records (b_train.jsonl, c_train.jsonl): read_conversations.
#include "fuzz_support.h"
#include "ragruss/dataset/dataset.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = ragruss::fuzz::write_input(data, size, "c_train.jsonl");
  ragruss::fuzz::expect_clean([&] { ragruss::dataset::read_conversations(path); });
  return 0;
}
