// HDF5 volumes (.h5, dataset "volume" with the ragruss.volume attributes): read_hdf5_volume on
// arbitrary bytes. libhdf5 itself is not instrumented; a crash inside it is still reported.
#include "fuzz_support.h"
#include "ragruss/volume/io.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = ragruss::fuzz::write_input(data, size, "input.h5");
  ragruss::fuzz::expect_clean([&] { ragruss::volume::read_hdf5_volume(path); });
  return 0;
}
