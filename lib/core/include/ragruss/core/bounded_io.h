#pragma once
// Reading outside text under size bounds: a file or a line larger than its bound is refused with one
// ragruss::Error naming the size and the bound, before it is read into memory (a corrupt or hostile
// input cannot make a reader buffer gigabytes). Configs, manifests and JSONL records go through here.
#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <string>

namespace ragruss {

// Configs (YAML), manifests and other JSON documents: far above any real one (the largest shipped
// config is a few KB, a bundle.json tens of KB).
inline constexpr std::uint64_t kMaxTextFileBytes = std::uint64_t{64} << 20;  // 64 MiB
// One JSONL record (a conversation sample is ~1 KB; a dataset-C sample with 64 contexts ~100 KB).
inline constexpr std::uint64_t kMaxJsonLineBytes = std::uint64_t{16} << 20;  // 16 MiB

// Reads a whole file of at most max_bytes. Missing or unreadable files, and larger ones
// ("<path>: 2147483648 bytes, more than the 67108864-byte limit for a text file"), throw Error.
std::string read_text_file_bounded(const std::filesystem::path& path, std::uint64_t max_bytes = kMaxTextFileBytes);

// Reads the next line (without its '\n'; a trailing '\r' is kept) into `line`; returns false at the
// end of the input. A line longer than max_bytes throws Error "<where>: line longer than N bytes"
// after buffering at most max_bytes + 1 bytes of it.
bool read_line_bounded(std::istream& in, std::string& line, const std::string& where,
                       std::uint64_t max_bytes = kMaxJsonLineBytes);

}  // namespace ragruss
