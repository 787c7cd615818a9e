#pragma once
// File helpers: whole-file reads with clear errors, atomic outputs, SHA-256.
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace ragruss {

// Reads a whole file; a missing or unreadable file throws Error naming it.
std::string read_text_file(const std::filesystem::path& path);
std::vector<std::uint8_t> read_binary_file(const std::filesystem::path& path);

// Writes `bytes` to `path` through a temporary file in the same folder, renamed when complete.
void write_file_atomic(const std::filesystem::path& path, std::string_view bytes);

// An output written by any library under a temporary name next to `final_path` (same extension, so
// writers that pick the format from it still work). commit() renames it into place; destruction
// without commit() removes the temporary, so an interrupted writer leaves no file that looks finished.
class AtomicOutput {
 public:
  explicit AtomicOutput(std::filesystem::path final_path);
  ~AtomicOutput();
  AtomicOutput(const AtomicOutput&) = delete;
  AtomicOutput& operator=(const AtomicOutput&) = delete;

  const std::filesystem::path& temp_path() const { return temp_path_; }
  const std::filesystem::path& final_path() const { return final_path_; }
  void commit();

 private:
  std::filesystem::path final_path_;
  std::filesystem::path temp_path_;
  bool committed_ = false;
};

// Runs writer(temp_path) and renames on success; any exception removes the temporary and rethrows.
template <class F>
void write_atomically(const std::filesystem::path& path, F&& writer) {
  AtomicOutput out(path);
  writer(out.temp_path());
  out.commit();
}

// Creates `dir` (and parents) and checks that a file can be written in it; throws Error otherwise.
void ensure_output_dir(const std::filesystem::path& dir);

// SHA-256 as lowercase hex.
std::string sha256_hex(std::string_view bytes);
std::string sha256_file(const std::filesystem::path& path);

}  // namespace ragruss
