#pragma once
// Helpers shared by the volume readers and writers (not installed).
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "ragruss/volume/io.h"

namespace ragruss::volume::detail {

// A read-only file with its size; every failure throws Error naming the file.
class InputFile {
 public:
  explicit InputFile(const std::filesystem::path& path);
  ~InputFile();
  InputFile(const InputFile&) = delete;
  InputFile& operator=(const InputFile&) = delete;

  std::uint64_t size() const { return size_; }
  const std::filesystem::path& path() const { return path_; }
  // Reads exactly n bytes at `offset` into dst; `what` names the block in the truncation message.
  void read_at(std::uint64_t offset, void* dst, std::size_t n, const std::string& what);
  // Up to n bytes at offset (fewer at the end of the file).
  std::string read_prefix(std::size_t n);

 private:
  std::filesystem::path path_;
  std::FILE* f_ = nullptr;
  std::uint64_t size_ = 0;
};

// zlib's worst-case ratio is about 1032:1; a declared uncompressed size above this bound for the
// stored compressed bytes cannot be genuine, so it is rejected before allocating.
inline constexpr std::uint64_t kMaxInflateRatio = 1100;

// Inflates a zlib (gzip = false) or gzip (gzip = true) stream that must produce exactly `expected`
// bytes. `where` prefixes every message ("a.mha: CompressedData").
std::vector<std::uint8_t> inflate_exact(const std::uint8_t* src, std::size_t n, std::size_t expected, bool gzip,
                                        const std::string& where);
// A zero-filled buffer of n bytes; an allocation failure becomes an Error naming `where` (a file's
// declared sizes are checked before this, so it only fires for genuinely huge volumes).
std::vector<std::uint8_t> allocate_bytes(std::uint64_t n, const std::string& where);
// zlib stream of `bytes` at `level` [1, 9].
std::string deflate_zlib(const std::uint8_t* bytes, std::size_t n, int level);

// Reverses the byte order of each element_size-byte element in place.
void swap_bytes(std::uint8_t* data, std::size_t n, std::size_t element_size);
bool host_is_little_endian();

// The lines of a text header read as a prefix of its file (MetaImage, NRRD): next() yields each
// complete line with any '\r' removed, and says when the prefix ran out, either at the end of the
// file or mid-line (the caller then reads a longer prefix and starts again).
class HeaderLines {
 public:
  enum class Next { line, end_of_file, need_more };
  HeaderLines(const std::string& text, bool whole_file) : text_(text), whole_file_(whole_file) {}
  Next next(std::string_view& line);
  std::size_t offset() const { return pos_; }   // just past the last line's newline
  int line_number() const { return line_no_; }  // 1-based number of the last line

 private:
  const std::string& text_;
  bool whole_file_;
  std::size_t pos_ = 0;
  int line_no_ = 0;
};

// Lower-case extension with a leading dot (".mha").
std::string lower_extension(const std::filesystem::path& path);
std::string trim(std::string_view s);
// Whitespace-separated tokens.
std::vector<std::string> split_ws(std::string_view s);
// Strict number parsing (whole token, finite).
bool parse_double_token(const std::string& s, double& out);
bool parse_int_token(const std::string& s, long long& out);
// Quoted, shortened rendering of untrusted text for messages (non-printable bytes escaped).
std::string quote(std::string_view s);

// Bytes for `geometry` of `type`, with an overflow-safe product; throws naming `where`.
std::uint64_t checked_byte_count(const std::array<long long, 3>& size, PixelType type, const std::string& where);

}  // namespace ragruss::volume::detail
