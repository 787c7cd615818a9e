// safetensors: read_safetensors_bytes on arbitrary bytes (the memory-mapped reader parses the same
// way). Every accepted tensor is copied out, so a view past the buffer is an ASan report.
#include <ATen/ATen.h>

#include "fuzz_support.h"
#include "ragruss/checkpoint/checkpoint.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  ragruss::fuzz::expect_clean([&] {
    const auto file = ragruss::checkpoint::read_safetensors_bytes(
        std::string(reinterpret_cast<const char*>(data), size), "input.safetensors");
    for (const auto& [name, t] : file.tensors) t.clone();
  });
  return 0;
}
