#include "ragruss/core/bounded_io.h"

#include <cerrno>
#include <cstring>
#include <fstream>
#include <istream>
#include <system_error>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"

namespace fs = std::filesystem;

namespace ragruss {

std::string read_text_file_bounded(const fs::path& path, std::uint64_t max_bytes) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    std::error_code ec;
    if (!fs::exists(path, ec)) throw Error(path.string() + ": no such file", ErrorKind::missing_file);
    throw_file_error(path, "cannot open for reading", err);
  }
  std::error_code ec;
  const bool regular = fs::is_regular_file(path, ec);
  const std::uint64_t size = regular ? fs::file_size(path, ec) : 0;
  RAGRUSS_CHECK(!regular || ec || size <= max_bytes, path.string()
                                                         << ": " << size << " bytes, more than the " << max_bytes
                                                         << "-byte limit for a text file (not a config or manifest?)");
  // The size check again while reading: pipes, and files that grow while read.
  std::string out;
  if (regular && !ec) out.reserve(static_cast<std::size_t>(size));
  char buffer[65536];
  while (in) {
    in.read(buffer, sizeof buffer);
    out.append(buffer, static_cast<std::size_t>(in.gcount()));
    RAGRUSS_CHECK(out.size() <= max_bytes, path.string() << ": more than the " << max_bytes
                                                         << "-byte limit for a text file (not a config or manifest?)");
  }
  if (in.bad()) throw Error(path.string() + ": read failed");
  return out;
}

bool read_line_bounded(std::istream& in, std::string& line, const std::string& where, std::uint64_t max_bytes) {
  line.clear();
  std::istream::sentry ok(in, /*noskipws=*/true);
  if (!ok) return false;
  std::streambuf* sb = in.rdbuf();
  bool any = false;
  for (;;) {
    const int c = sb->sbumpc();
    if (c == std::char_traits<char>::eof()) {
      in.setstate(std::ios::eofbit);
      if (!any) in.setstate(std::ios::failbit);
      return any;
    }
    any = true;
    if (c == '\n') return true;
    RAGRUSS_CHECK(line.size() < max_bytes,
                  where << ": line longer than " << max_bytes << " bytes (not a JSONL file of ragruss?)");
    line.push_back(static_cast<char>(c));
  }
}

}  // namespace ragruss
