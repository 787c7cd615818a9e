// NRRD (.nrrd, attached data, raw or gzip): read_nrrd on arbitrary bytes.
#include "fuzz_support.h"
#include "ragruss/volume/io.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = ragruss::fuzz::write_input(data, size, "input.nrrd");
  ragruss::fuzz::expect_clean([&] { ragruss::volume::read_nrrd(path); });
  return 0;
}
