#include "io_internal.h"

#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <new>
#include <stdexcept>

#include "ragruss/core/error.h"

namespace ragruss::volume::detail {

InputFile::InputFile(const std::filesystem::path& path) : path_(path) {
  std::error_code ec;
  RAGRUSS_CHECK_FOUND(std::filesystem::exists(path, ec), path.string() << ": file not found");
  RAGRUSS_CHECK(!std::filesystem::is_directory(path, ec), path.string() << ": is a folder, expected a file");
  f_ = std::fopen(path.c_str(), "rb");
  RAGRUSS_CHECK(f_ != nullptr, path.string() << ": cannot open: " << std::strerror(errno));
  const auto sz = std::filesystem::file_size(path, ec);
  RAGRUSS_CHECK(!ec, path.string() << ": cannot read its size: " << ec.message());
  size_ = sz;
}

InputFile::~InputFile() {
  if (f_) std::fclose(f_);
}

void InputFile::read_at(std::uint64_t offset, void* dst, std::size_t n, const std::string& what) {
  RAGRUSS_CHECK(offset <= size_ && n <= size_ - offset, path_.string() << ": truncated data: " << what << " needs " << n
                                                                       << " bytes at offset " << offset
                                                                       << ", the file has " << size_ << " bytes");
  if (n == 0) return;
  RAGRUSS_CHECK(::fseeko(f_, static_cast<off_t>(offset), SEEK_SET) == 0,
                path_.string() << ": cannot seek to " << offset << ": " << std::strerror(errno));
  const std::size_t got = std::fread(dst, 1, n, f_);
  RAGRUSS_CHECK(got == n,
                path_.string() << ": truncated data: " << what << ": read " << got << " of " << n << " bytes");
}

std::string InputFile::read_prefix(std::size_t n) {
  const std::size_t take = static_cast<std::size_t>(std::min<std::uint64_t>(n, size_));
  std::string out(take, '\0');
  read_at(0, out.data(), take, "header");
  return out;
}

std::vector<std::uint8_t> allocate_bytes(std::uint64_t n, const std::string& where) {
  try {
    return std::vector<std::uint8_t>(static_cast<std::size_t>(n));
  } catch (const std::bad_alloc&) {
  } catch (const std::length_error&) {
  }
  RAGRUSS_FAIL(where << ": cannot allocate " << n << " bytes for the voxel data");
}

std::vector<std::uint8_t> inflate_exact(const std::uint8_t* src, std::size_t n, std::size_t expected, bool gzip,
                                        const std::string& where) {
  const char* kind = gzip ? "gzip" : "zlib";
  RAGRUSS_CHECK(expected / kMaxInflateRatio <= n,
                where << ": " << n << " compressed bytes cannot hold " << expected << " bytes of voxel data");
  std::vector<std::uint8_t> out = allocate_bytes(expected, where);
  z_stream zs;
  std::memset(&zs, 0, sizeof(zs));
  // 15 + 16: gzip wrapper only; 15: zlib wrapper only.
  RAGRUSS_CHECK(inflateInit2(&zs, gzip ? 15 + 16 : 15) == Z_OK,
                where << ": cannot initialise the " << kind << " decoder");
  struct End {
    z_stream* z;
    ~End() { inflateEnd(z); }
  } end{&zs};
  std::size_t in_pos = 0, out_pos = 0;
  constexpr std::size_t kChunk = std::size_t(1) << 30;  // z_stream counts are 32-bit
  int rc = Z_OK;
  while (true) {
    if (zs.avail_in == 0 && in_pos < n) {
      const std::size_t take = std::min(kChunk, n - in_pos);
      zs.next_in = const_cast<Bytef*>(src + in_pos);
      zs.avail_in = static_cast<uInt>(take);
      in_pos += take;
    }
    std::uint8_t spare = 0;  // one byte past the end detects streams longer than declared
    const bool at_end = out_pos == expected;
    const std::size_t room = at_end ? 1 : std::min(kChunk, expected - out_pos);
    zs.next_out = at_end ? &spare : out.data() + out_pos;
    zs.avail_out = static_cast<uInt>(room);
    rc = inflate(&zs, Z_NO_FLUSH);
    const std::size_t produced = room - zs.avail_out;
    if (at_end) {
      RAGRUSS_CHECK(produced == 0,
                    where << ": the " << kind << " stream holds more than the declared " << expected << " bytes");
    } else {
      out_pos += produced;
    }
    if (rc == Z_STREAM_END) break;
    RAGRUSS_CHECK(rc == Z_OK || rc == Z_BUF_ERROR, where << ": corrupt " << kind << " stream ("
                                                         << (zs.msg ? zs.msg : "error " + std::to_string(rc)) << ")");
    if (rc == Z_BUF_ERROR && zs.avail_in == 0 && in_pos >= n) {
      RAGRUSS_FAIL(where << ": truncated " << kind << " stream: " << out_pos << " of " << expected << " bytes decoded");
    }
    if (produced == 0 && zs.avail_in == 0 && in_pos >= n)
      RAGRUSS_FAIL(where << ": truncated " << kind << " stream: " << out_pos << " of " << expected << " bytes decoded");
  }
  RAGRUSS_CHECK(out_pos == expected,
                where << ": the " << kind << " stream ends after " << out_pos << " bytes, expected " << expected);
  return out;
}

std::string deflate_zlib(const std::uint8_t* bytes, std::size_t n, int level) {
  RAGRUSS_CHECK(level >= 1 && level <= 9, "compression_level: expected [1, 9], got " << level);
  uLongf bound = compressBound(static_cast<uLong>(n));
  std::string out(bound, '\0');
  const int rc = compress2(reinterpret_cast<Bytef*>(out.data()), &bound, bytes, static_cast<uLong>(n), level);
  RAGRUSS_CHECK(rc == Z_OK, "zlib compression failed (error " << rc << ")");
  out.resize(bound);
  return out;
}

void swap_bytes(std::uint8_t* data, std::size_t n, std::size_t element_size) {
  if (element_size <= 1) return;
  for (std::size_t i = 0; i + element_size <= n; i += element_size) std::reverse(data + i, data + i + element_size);
}

bool host_is_little_endian() {
  const std::uint16_t one = 1;
  std::uint8_t first = 0;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

std::string lower_extension(const std::filesystem::path& path) {
  std::string e = path.extension().string();
  for (auto& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

std::string trim(std::string_view s) {
  std::size_t b = 0, e = s.size();
  while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
  return std::string(s.substr(b, e - b));
}

std::vector<std::string> split_ws(std::string_view s) {
  std::vector<std::string> out;
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
    std::size_t j = i;
    while (j < s.size() && !std::isspace(static_cast<unsigned char>(s[j]))) ++j;
    if (j > i) out.emplace_back(s.substr(i, j - i));
    i = j;
  }
  return out;
}

bool parse_double_token(const std::string& s, double& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(s.c_str(), &end);
  if (end != s.c_str() + s.size() || errno == ERANGE || !std::isfinite(v)) return false;
  out = v;
  return true;
}

bool parse_int_token(const std::string& s, long long& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  if (end != s.c_str() + s.size() || errno == ERANGE) return false;
  out = v;
  return true;
}

std::string quote(std::string_view s) {
  std::string out = "\"";
  const std::size_t limit = 48;
  for (std::size_t i = 0; i < s.size() && i < limit; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c >= 32 && c < 127 && c != '"') {
      out += static_cast<char>(c);
    } else {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\x%02x", c);
      out += buf;
    }
  }
  if (s.size() > limit) out += "...";
  return out + "\"";
}

std::uint64_t checked_byte_count(const std::array<long long, 3>& size, PixelType type, const std::string& where) {
  // 2^31 voxels per axis and 2^40 bytes overall bound every real volume and keep products exact.
  constexpr long long kMaxAxis = (1LL << 31) - 1;
  constexpr std::uint64_t kMaxBytes = std::uint64_t(1) << 40;
  std::uint64_t bytes = pixel_size(type);
  for (int a = 0; a < 3; ++a) {
    RAGRUSS_CHECK(size[a] >= 1 && size[a] <= kMaxAxis,
                  where << ": size " << size[a] << " on axis " << a << " is out of range [1, " << kMaxAxis << "]");
    bytes *= static_cast<std::uint64_t>(size[a]);
    RAGRUSS_CHECK(bytes <= kMaxBytes, where << ": " << size[0] << " x " << size[1] << " x " << size[2]
                                            << " voxels exceed the supported volume size");
  }
  return bytes;
}

HeaderLines::Next HeaderLines::next(std::string_view& line) {
  if (pos_ >= text_.size()) return whole_file_ ? Next::end_of_file : Next::need_more;
  const std::size_t nl = text_.find('\n', pos_);
  if (nl == std::string::npos && !whole_file_) return Next::need_more;
  const std::size_t end = nl == std::string::npos ? text_.size() : nl;
  line = std::string_view(text_.data() + pos_, end - pos_);
  pos_ = nl == std::string::npos ? text_.size() : nl + 1;
  ++line_no_;
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  return Next::line;
}

}  // namespace ragruss::volume::detail
