// PyTorch zip checkpoints as torch.save writes them: <archive>/data.pkl plus one <archive>/data/<key>
// record per storage. The zip is read by libtorch's PyTorchStreamReader; the pickle by our own
// restricted unpickler (pickle.cpp), never by Python's or libtorch's.
#include <caffe2/serialize/inline_container.h>
#include <torch/torch.h>

#include <algorithm>
#include <cstdint>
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

// Little-endian fields of the zip records.
std::uint64_t le(const unsigned char* p, int bytes) {
  std::uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

// Reads `n` bytes at `offset` (both checked against the file size by the caller).
std::string read_at(std::ifstream& in, std::uint64_t offset, std::uint64_t n) {
  std::string buf(static_cast<std::size_t>(n), '\0');
  in.seekg(static_cast<std::streamoff>(offset));
  in.read(buf.data(), static_cast<std::streamsize>(n));
  RAGRUSS_CHECK(static_cast<std::uint64_t>(in.gcount()) == n,
                "zip: cannot read " << n << " bytes at offset " << offset);
  return buf;
}

// The zip's central directory, checked before libtorch's reader sees the file: every entry's sizes
// and offset (zip64 ones from their extra field) lie within the file, and a stored entry (torch.save
// stores every record uncompressed) holds no more than it occupies, so that no record can make the
// reader allocate more than the file's size (it allocates a record's claimed size before reading it).
void check_zip_directory(std::ifstream& in, std::uint64_t file_size) {
  constexpr std::uint64_t kEocd = 22, kMaxComment = 65535, k32 = 0xFFFFFFFFULL;
  RAGRUSS_CHECK(file_size >= kEocd, "zip: " << file_size << " bytes, shorter than an end-of-directory record");
  const std::uint64_t tail_size = std::min(file_size, kEocd + kMaxComment);
  const std::string tail = read_at(in, file_size - tail_size, tail_size);
  const auto* t = reinterpret_cast<const unsigned char*>(tail.data());
  std::int64_t at = -1;
  for (std::int64_t i = static_cast<std::int64_t>(tail_size - kEocd); i >= 0; --i)
    if (le(t + i, 4) == 0x06054b50ULL) {
      at = i;
      break;
    }
  RAGRUSS_CHECK(at >= 0, "zip: no end-of-central-directory record (truncated?)");
  std::uint64_t entries = le(t + at + 10, 2), cd_size = le(t + at + 12, 4), cd_offset = le(t + at + 16, 4);
  const std::uint64_t eocd_offset = file_size - tail_size + static_cast<std::uint64_t>(at);
  if ((entries == 0xFFFF || cd_size == k32 || cd_offset == k32) && eocd_offset >= 20) {
    const std::string loc = read_at(in, eocd_offset - 20, 20);
    const auto* l = reinterpret_cast<const unsigned char*>(loc.data());
    RAGRUSS_CHECK(le(l, 4) == 0x07064b50ULL, "zip: zip64 sizes without a zip64 end-of-directory locator");
    const std::uint64_t z = le(l + 8, 8);
    RAGRUSS_CHECK(z <= file_size - 56,
                  "zip: zip64 end-of-directory record at " << z << ", beyond the file's " << file_size << " bytes");
    const std::string rec = read_at(in, z, 56);
    const auto* r = reinterpret_cast<const unsigned char*>(rec.data());
    RAGRUSS_CHECK(le(r, 4) == 0x06064b50ULL, "zip: no zip64 end-of-directory record where its locator points");
    entries = le(r + 32, 8);
    cd_size = le(r + 40, 8);
    cd_offset = le(r + 48, 8);
  }
  RAGRUSS_CHECK(cd_offset <= file_size && cd_size <= file_size - cd_offset,
                "zip: central directory of " << cd_size << " bytes at offset " << cd_offset << " exceeds the file's "
                                             << file_size << " bytes");
  RAGRUSS_CHECK(entries <= cd_size / 46,
                "zip: " << entries << " entries cannot fit a " << cd_size << "-byte central directory");
  const std::string cd = read_at(in, cd_offset, cd_size);
  const auto* c = reinterpret_cast<const unsigned char*>(cd.data());
  std::uint64_t pos = 0;
  for (std::uint64_t e = 0; e < entries; ++e) {
    RAGRUSS_CHECK(pos + 46 <= cd_size && le(c + pos, 4) == 0x02014b50ULL,
                  "zip: central directory entry " << e << " is corrupt");
    const std::uint64_t method = le(c + pos + 10, 2), name_len = le(c + pos + 28, 2), extra_len = le(c + pos + 30, 2),
                        comment_len = le(c + pos + 32, 2);
    std::uint64_t compressed = le(c + pos + 20, 4), size = le(c + pos + 24, 4), offset = le(c + pos + 42, 4);
    RAGRUSS_CHECK(pos + 46 + name_len + extra_len + comment_len <= cd_size,
                  "zip: central directory entry " << e << " runs past the directory");
    const std::string name(reinterpret_cast<const char*>(c + pos + 46), static_cast<std::size_t>(name_len));
    // Zip64 extended information (header 0x0001): 8-byte values for the fields marked 0xFFFFFFFF, in order.
    std::uint64_t x = pos + 46 + name_len;
    const std::uint64_t x_end = x + extra_len;
    while (x + 4 <= x_end) {
      const std::uint64_t id = le(c + x, 2), len = le(c + x + 2, 2);
      RAGRUSS_CHECK(x + 4 + len <= x_end, "zip: record '" << name << "': extra field runs past its entry");
      if (id == 0x0001) {
        std::uint64_t f = x + 4;
        for (std::uint64_t* v : {&size, &compressed, &offset})
          if (*v == k32) {
            RAGRUSS_CHECK(f + 8 <= x + 4 + len, "zip: record '" << name << "': zip64 field missing");
            *v = le(c + f, 8);
            f += 8;
          }
      }
      x += 4 + len;
    }
    RAGRUSS_CHECK(offset < file_size && compressed <= file_size - offset,
                  "zip: record '" << name << "' claims " << compressed << " bytes at offset " << offset
                                  << ", beyond the file's " << file_size << " bytes");
    RAGRUSS_CHECK(method != 0 || size == compressed, "zip: record '" << name << "' is stored (uncompressed) but claims "
                                                                     << size << " bytes in " << compressed);
    RAGRUSS_CHECK(method == 0 || size / 1032 <= compressed,  // deflate expands at most ~1032:1
                  "zip: record '" << name << "' claims " << size << " bytes from " << compressed << " compressed");
    pos += 46 + name_len + extra_len + comment_len;
  }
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
      in.clear();
      check_zip_directory(in, static_cast<std::uint64_t>(fs::file_size(path)));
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
