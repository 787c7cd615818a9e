// safetensors: 8-byte little-endian header length N, N bytes of JSON, then one data buffer that the
// tensors tile exactly. Read memory-mapped; tensors view the mapping where alignment allows.
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <memory>

#include "dtypes.h"
#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/write_error.h"

namespace fs = std::filesystem;

namespace ragruss::checkpoint {

namespace {

// The reference reader's limit: a larger header is rejected before it is read.
constexpr std::uint64_t kMaxHeaderBytes = 100'000'000;

static_assert(sizeof(void*) == 8, "64-bit host required");

bool host_is_little_endian() {
  const std::uint16_t one = 1;
  std::uint8_t first = 0;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

// A read-only view of a whole file, kept alive by every tensor that points into it. MAP_PRIVATE with
// write permission: an in-place op on a loaded tensor modifies private copy-on-write pages, never the
// file and never a segfault.
class Mapping {
 public:
  explicit Mapping(const fs::path& path) {
    fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) {
      if (!fs::exists(path)) throw Error(path.string() + ": no such file", ErrorKind::missing_file);
      RAGRUSS_FAIL(path.string() << ": cannot open for reading: " << std::strerror(errno));
    }
    struct stat st {};
    if (::fstat(fd_, &st) != 0) {
      const int err = errno;
      ::close(fd_);
      RAGRUSS_FAIL(path.string() << ": cannot stat: " << std::strerror(err));
    }
    if (!S_ISREG(st.st_mode)) {
      ::close(fd_);
      RAGRUSS_FAIL(path.string() << ": not a regular file");
    }
    size_ = static_cast<std::size_t>(st.st_size);
    if (size_ > 0) {
      void* p = ::mmap(nullptr, size_, PROT_READ | PROT_WRITE, MAP_PRIVATE, fd_, 0);
      if (p == MAP_FAILED) {
        const int err = errno;
        ::close(fd_);
        RAGRUSS_FAIL(path.string() << ": cannot memory-map: " << std::strerror(err));
      }
      data_ = static_cast<std::uint8_t*>(p);
    }
  }
  ~Mapping() {
    if (data_) ::munmap(data_, size_);
    if (fd_ >= 0) ::close(fd_);
  }
  Mapping(const Mapping&) = delete;
  Mapping& operator=(const Mapping&) = delete;

  std::uint8_t* data() const { return data_; }
  std::size_t size() const { return size_; }

 private:
  int fd_ = -1;
  std::uint8_t* data_ = nullptr;
  std::size_t size_ = 0;
};

// Strict UTF-8 (no overlongs, no surrogates, max U+10FFFF), as Rust's str::from_utf8.
bool valid_utf8(const std::uint8_t* s, std::size_t n) {
  std::size_t i = 0;
  while (i < n) {
    const std::uint8_t c = s[i];
    if (c < 0x80) {
      ++i;
      continue;
    }
    std::size_t len = 0;
    std::uint32_t cp = 0;
    if ((c & 0xE0) == 0xC0) {
      len = 2;
      cp = c & 0x1F;
    } else if ((c & 0xF0) == 0xE0) {
      len = 3;
      cp = c & 0x0F;
    } else if ((c & 0xF8) == 0xF0) {
      len = 4;
      cp = c & 0x07;
    } else {
      return false;
    }
    if (i + len > n) return false;
    for (std::size_t k = 1; k < len; ++k) {
      if ((s[i + k] & 0xC0) != 0x80) return false;
      cp = (cp << 6) | (s[i + k] & 0x3F);
    }
    if ((len == 2 && cp < 0x80) || (len == 3 && cp < 0x800) || (len == 4 && cp < 0x10000)) return false;
    if (cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return false;
    i += len;
  }
  return true;
}

std::uint64_t json_uint(const nlohmann::json& v, const std::string& what) {
  RAGRUSS_CHECK(v.is_number_unsigned() || (v.is_number_integer() && v.get<std::int64_t>() >= 0),
                what << ": expected a non-negative integer, got " << v.dump());
  return v.get<std::uint64_t>();
}

struct Entry {
  std::string name;
  at::ScalarType dtype;
  std::vector<std::int64_t> shape;
  std::uint64_t begin = 0, end = 0;
};

// Parses a whole safetensors file held at `bytes`; tensors view it and keep `owner` alive.
SafetensorsFile parse_safetensors(std::uint8_t* bytes, std::size_t file_size, const std::shared_ptr<void>& owner) {
  RAGRUSS_CHECK(host_is_little_endian(), "safetensors reading needs a little-endian host");
  RAGRUSS_CHECK(file_size >= 8,
                "truncated safetensors file: " << file_size << " bytes, shorter than the 8-byte header length");
  std::uint64_t header_len = 0;
  for (int i = 7; i >= 0; --i) header_len = (header_len << 8) | bytes[i];
  RAGRUSS_CHECK(header_len <= kMaxHeaderBytes,
                "safetensors header length " << header_len << " exceeds the limit of " << kMaxHeaderBytes << " bytes");
  RAGRUSS_CHECK(header_len <= file_size - 8, "safetensors header length "
                                                 << header_len << " runs past the end of the file (" << file_size
                                                 << " bytes)");
  const std::uint8_t* header = bytes + 8;
  RAGRUSS_CHECK(valid_utf8(header, header_len), "safetensors header is not valid UTF-8");
  // The reference reader requires the JSON object to start the header; trailing spaces are padding.
  RAGRUSS_CHECK(header_len > 0 && header[0] == '{', "safetensors header does not start with '{'");
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(header, header + header_len);
  } catch (const nlohmann::json::exception& e) {
    RAGRUSS_FAIL("safetensors header is not valid JSON: " << e.what());
  }
  RAGRUSS_CHECK(doc.is_object(), "safetensors header is not a JSON object");

  SafetensorsFile out;
  std::vector<Entry> entries;
  entries.reserve(doc.size());
  for (const auto& [name, info] : doc.items()) {
    if (name == "__metadata__") {
      RAGRUSS_CHECK(info.is_object(), "__metadata__: expected an object of strings");
      for (const auto& [k, v] : info.items()) {
        RAGRUSS_CHECK(v.is_string(), "__metadata__." << k << ": expected a string, got " << v.dump());
        out.metadata[k] = v.get<std::string>();
      }
      continue;
    }
    RAGRUSS_CHECK(info.is_object(), "tensor '" << name << "': expected an object");
    Entry e;
    e.name = name;
    RAGRUSS_CHECK(info.contains("dtype") && info["dtype"].is_string(),
                  "tensor '" << name << "': missing string 'dtype'");
    e.dtype = detail::dtype_from_safetensors(info["dtype"].get<std::string>(), name);
    RAGRUSS_CHECK(info.contains("shape") && info["shape"].is_array(), "tensor '" << name << "': missing array 'shape'");
    RAGRUSS_CHECK(info.contains("data_offsets") && info["data_offsets"].is_array() && info["data_offsets"].size() == 2,
                  "tensor '" << name << "': missing 'data_offsets' [begin, end]");
    std::uint64_t numel = 1;
    bool overflow = false;
    for (const auto& d : info["shape"]) {
      const std::uint64_t dim = json_uint(d, "tensor '" + name + "': shape");
      RAGRUSS_CHECK(dim <= static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()),
                    "tensor '" << name << "': shape dimension " << dim << " too large");
      e.shape.push_back(static_cast<std::int64_t>(dim));
      if (dim != 0 && numel > std::numeric_limits<std::uint64_t>::max() / dim) overflow = true;
      numel *= dim;
    }
    e.begin = json_uint(info["data_offsets"][0], "tensor '" + name + "': data_offsets[0]");
    e.end = json_uint(info["data_offsets"][1], "tensor '" + name + "': data_offsets[1]");
    const std::uint64_t elem = c10::elementSize(e.dtype);
    RAGRUSS_CHECK(!overflow && numel <= std::numeric_limits<std::uint64_t>::max() / elem,
                  "tensor '" << name << "': shape overflows the element count");
    RAGRUSS_CHECK(e.end >= e.begin,
                  "tensor '" << name << "': data_offsets [" << e.begin << ", " << e.end << "] end before begin");
    RAGRUSS_CHECK(e.end - e.begin == numel * elem, "tensor '" << name << "': data_offsets span " << (e.end - e.begin)
                                                              << " bytes but dtype " << info["dtype"].get<std::string>()
                                                              << " and shape " << info["shape"].dump() << " need "
                                                              << numel * elem);
    entries.push_back(std::move(e));
  }

  // The tensors must tile the buffer from 0 with no overlap and no hole, and end at the file's end.
  std::sort(entries.begin(), entries.end(),
            [](const Entry& a, const Entry& b) { return a.begin != b.begin ? a.begin < b.begin : a.end < b.end; });
  const std::uint64_t buffer_size = file_size - 8 - header_len;
  std::uint64_t expected = 0;
  const Entry* previous = nullptr;
  for (const Entry& e : entries) {
    if (e.begin < expected) {
      RAGRUSS_FAIL("tensor '" << e.name << "': data_offsets [" << e.begin << ", " << e.end << "] overlap tensor '"
                              << previous->name << "' ending at " << expected);
    }
    if (e.begin > expected) {
      RAGRUSS_FAIL("tensor '" << e.name << "': data_offsets [" << e.begin << ", " << e.end << "] leave a hole of "
                              << (e.begin - expected) << " bytes after offset " << expected);
    }
    RAGRUSS_CHECK(e.end <= buffer_size, "tensor '" << e.name << "': data_offsets [" << e.begin << ", " << e.end
                                                   << "] run past the data buffer (" << buffer_size << " bytes)");
    expected = e.end;
    previous = &e;
  }
  RAGRUSS_CHECK(expected == buffer_size, "the tensors cover "
                                             << expected << " bytes but the data buffer after the header has "
                                             << buffer_size << " (the buffer must end at the file's end)");

  std::uint8_t* buffer = bytes + 8 + header_len;
  for (const Entry& e : entries) {
    const std::size_t nbytes = e.end - e.begin;
    std::uint8_t* ptr = buffer + e.begin;
    if (e.dtype == at::kBool) {
      // Bytes other than 0/1 would be undefined booleans in torch.
      for (std::size_t i = 0; i < nbytes; ++i)
        RAGRUSS_CHECK(ptr[i] <= 1, "tensor '" << e.name << "': BOOL byte " << int(ptr[i]) << " at element " << i
                                              << " is neither 0 nor 1");
    }
    const auto options = at::TensorOptions().dtype(e.dtype).device(at::kCPU);
    at::Tensor t;
    if (nbytes == 0) {
      t = at::empty(e.shape, options);
    } else if (reinterpret_cast<std::uintptr_t>(ptr) % c10::elementSize(e.dtype) == 0) {
      t = torch::from_blob(
          ptr, e.shape, [owner](void*) { /* keeps the mapping alive */ }, options);
    } else {
      t = at::empty(e.shape, options);
      std::memcpy(t.data_ptr(), ptr, nbytes);
    }
    out.tensors.emplace(e.name, std::move(t));
  }
  return out;
}

}  // namespace

SafetensorsFile read_safetensors(const fs::path& path) {
  return with_context(path.string(), [&] {
    auto mapping = std::make_shared<Mapping>(path);
    return parse_safetensors(mapping->data(), mapping->size(), mapping);
  });
}

SafetensorsFile read_safetensors_bytes(std::string bytes, const std::string& what) {
  return with_context(what, [&] {
    auto holder = std::make_shared<std::string>(std::move(bytes));
    return parse_safetensors(reinterpret_cast<std::uint8_t*>(holder->data()), holder->size(), holder);
  });
}

void write_safetensors(const fs::path& path, const TensorMap& tensors,
                       const std::map<std::string, std::string>& metadata) {
  with_context("writing " + path.string(), [&] {
    RAGRUSS_CHECK(host_is_little_endian(), "safetensors writing needs a little-endian host");
    nlohmann::json header = nlohmann::json::object();
    if (!metadata.empty()) {
      nlohmann::json meta = nlohmann::json::object();
      for (const auto& [k, v] : metadata) meta[k] = v;
      header["__metadata__"] = meta;
    }
    std::vector<at::Tensor> contiguous;
    contiguous.reserve(tensors.size());
    std::uint64_t offset = 0;
    for (const auto& [name, tensor] : tensors) {
      RAGRUSS_CHECK(!name.empty(), "a tensor has an empty name");
      RAGRUSS_CHECK(name != "__metadata__", "'__metadata__' is reserved and cannot name a tensor");
      RAGRUSS_CHECK(tensor.defined(), "tensor '" << name << "' is undefined");
      const std::string dtype = detail::dtype_to_safetensors(tensor.scalar_type(), name);
      at::Tensor t = tensor.detach().to(at::kCPU).contiguous();
      const std::uint64_t nbytes = static_cast<std::uint64_t>(t.numel()) * t.element_size();
      header[name] = {{"dtype", dtype}, {"shape", t.sizes().vec()}, {"data_offsets", {offset, offset + nbytes}}};
      offset += nbytes;
      contiguous.push_back(std::move(t));
    }
    std::string json = header.dump();
    json.append((8 - json.size() % 8) % 8, ' ');
    write_atomically(path, [&](const fs::path& tmp) {
      errno = 0;
      std::ofstream os(tmp, std::ios::binary | std::ios::trunc);
      if (!os) throw_write_error("cannot open " + tmp.string() + " for writing", errno);
      std::uint8_t len[8];
      std::uint64_t n = json.size();
      for (int i = 0; i < 8; ++i) len[i] = static_cast<std::uint8_t>(n >> (8 * i));
      os.write(reinterpret_cast<const char*>(len), 8);
      os.write(json.data(), static_cast<std::streamsize>(json.size()));
      for (const at::Tensor& t : contiguous) {
        const std::size_t nbytes = static_cast<std::size_t>(t.numel()) * t.element_size();
        if (nbytes) os.write(static_cast<const char*>(t.data_ptr()), static_cast<std::streamsize>(nbytes));
      }
      os.flush();
      if (!os) throw_write_error(tmp.string() + ": write failed", errno);
    });
  });
}

}  // namespace ragruss::checkpoint
