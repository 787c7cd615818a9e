// MetaImage (.mha, header and data in one file): read_metaimage on arbitrary bytes.
#include "fuzz_support.h"
#include "ragruss/volume/io.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = ragruss::fuzz::write_input(data, size, "input.mha");
  ragruss::fuzz::expect_clean([&] { ragruss::volume::read_metaimage(path); });
  return 0;
}
