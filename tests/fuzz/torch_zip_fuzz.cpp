// PyTorch zip checkpoints (torch.save): read_torch_zip on arbitrary bytes written to a file, through
// libtorch's zip reader (not instrumented; a crash inside it is still reported) and our restricted
// unpickler. Accepted tensors are copied out, so a view past its storage is an ASan report.
#include <ATen/ATen.h>

#include "fuzz_support.h"
#include "ragruss/checkpoint/checkpoint.h"

// A view with stride 0 may repeat one element any number of times (torch.save of an expanded
// tensor); such views are valid and are not copied.
constexpr std::int64_t kMaxCopiedElements = 1 << 20;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = ragruss::fuzz::write_input(data, size, "input.pt");
  ragruss::fuzz::expect_clean([&] {
    for (const auto& [name, t] : ragruss::checkpoint::read_torch_zip(path))
      if (t.numel() <= kMaxCopiedElements) t.clone();
  });
  return 0;
}
