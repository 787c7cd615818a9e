// PyTorch zip checkpoints as torch.save writes them: <archive>/data.pkl plus one <archive>/data/<key>
// record per storage. The zip is read by libtorch's PyTorchStreamReader; the pickle by our own
// restricted unpickler (pickle.cpp), never by Python's or libtorch's.
#include <caffe2/serialize/inline_container.h>
#include <torch/torch.h>

#include <fstream>
#include <memory>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/checkpoint/pickle.h"
#include "ragruss/core/error.h"

namespace fs = std::filesystem;

namespace ragruss::checkpoint {

namespace {

std::string first_line(const char* text) {
  std::string s(text);
  const auto nl = s.find('\n');
  return nl == std::string::npos ? s : s.substr(0, nl);
}

// Record bytes as a 1-D uint8 tensor owning the reader's buffer.
at::Tensor record_tensor(caffe2::serialize::PyTorchStreamReader& reader, const std::string& name) {
  RAGRUSS_CHECK(reader.hasRecord(name), "zip has no record '" << name << "'");
  auto [data, size] = reader.getRecord(name);
  if (size == 0) return at::empty({0}, at::kByte);
  void* ptr = data.get();
  auto owner = std::make_shared<at::DataPtr>(std::move(data));
  return torch::from_blob(
      ptr, {static_cast<std::int64_t>(size)}, [owner](void*) {}, at::TensorOptions().dtype(at::kByte));
}

}  // namespace

TensorMap read_torch_zip(const fs::path& path) {
  return with_context(path.string(), [&] {
    {
      std::ifstream in(path, std::ios::binary);
      if (!in) {
        RAGRUSS_CHECK_FOUND(fs::exists(path), "no such file");
        RAGRUSS_FAIL("cannot open for reading");
      }
      char magic[4] = {0, 0, 0, 0};
      in.read(magic, 4);
      const auto got = in.gcount();
      if (got >= 2 && static_cast<unsigned char>(magic[0]) == 0x80 && static_cast<unsigned char>(magic[1]) <= 5) {
        RAGRUSS_FAIL(
            "legacy (non-zip) torch.save format is not supported; re-save with torch.save(..., "
            "_use_new_zipfile_serialization=True)");
      }
      RAGRUSS_CHECK(got == 4 && magic[0] == 'P' && magic[1] == 'K' && magic[2] == 3 && magic[3] == 4,
                    "not a torch.save zip file (no zip signature)");
    }
    try {
      caffe2::serialize::PyTorchStreamReader reader(path.string());
      if (reader.hasRecord("byteorder")) {
        const at::Tensor order = record_tensor(reader, "byteorder");
        const std::string text(static_cast<const char*>(order.data_ptr()), static_cast<std::size_t>(order.numel()));
        RAGRUSS_CHECK(text == "little", "checkpoint byte order '" << text << "' is not supported (little-endian only)");
      }
      const at::Tensor pickle = record_tensor(reader, "data.pkl");
      const std::string_view bytes(static_cast<const char*>(pickle.data_ptr()),
                                   static_cast<std::size_t>(pickle.numel()));
      const StorageLoader loader = [&reader](const std::string& key) { return record_tensor(reader, "data/" + key); };
      return unpickle_state_dict(bytes, loader, "data.pkl");
    } catch (const c10::Error& e) {
      RAGRUSS_FAIL("not a readable torch.save zip: " << first_line(e.what_without_backtrace()));
    } catch (const std::bad_alloc&) {
      // A zip entry can claim any uncompressed size; the reader allocates it before reading.
      RAGRUSS_FAIL("not enough memory for a record of this zip (corrupt or hostile size?)");
    }
  });
}

}  // namespace ragruss::checkpoint
