// The restricted unpickler (unpickle_state_dict) on arbitrary bytes, without a zip around it. The
// storage loader returns the same 4096-byte buffer for the record keys torch.save uses ("0" to
// "15"; make_seeds.py gives every seed's storages that size) and throws Error for any other key, as
// the zip reader does for a missing record. Accepted tensors are copied out (views stay inside).
#include <ATen/ATen.h>

#include "fuzz_support.h"
#include "ragruss/checkpoint/pickle.h"
#include "ragruss/core/error.h"

namespace {

constexpr std::int64_t kRecordBytes = 4096;
// A view with stride 0 may repeat one element any number of times (torch.save of an expanded
// tensor); such views are valid and are not copied.
constexpr std::int64_t kMaxCopiedElements = 1 << 20;

at::Tensor load_record(const std::string& key) {
  bool known = false;
  for (int i = 0; i < 16 && !known; ++i) known = key == std::to_string(i);
  if (!known) throw ragruss::Error("zip has no record 'data/" + key + "'");
  return at::arange(kRecordBytes, at::kLong).remainder(251).to(at::kByte);  // values 0..250, bools not all valid
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view pickle(reinterpret_cast<const char*>(data), size);
  ragruss::fuzz::expect_clean([&] {
    for (const auto& [name, t] : ragruss::checkpoint::unpickle_state_dict(pickle, load_record, "data.pkl"))
      if (t.numel() <= kMaxCopiedElements) t.clone();
  });
  return 0;
}
