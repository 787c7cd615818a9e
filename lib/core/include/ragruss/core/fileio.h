#pragma once
// File helpers: whole-file reads with clear errors, atomic outputs, SHA-256.
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "ragruss/core/error.h"

namespace ragruss {

// The kind of Error for a system call that failed with `err` (errno) on a file: missing_file for
// ENOENT/ENOTDIR, environment for what the system refuses (EACCES, EPERM, EROFS, ENOSPC, EFBIG,
// EDQUOT, EIO, ...), bad_input otherwise (e.g. EISDIR).
ErrorKind error_kind_of_errno(int err);
// Error "<path>: <action>: <strerror(err)>" of that kind, with a hint for a full disk.
[[noreturn]] void throw_file_error(const std::filesystem::path& path, const std::string& action, int err);

// Reads a whole file; a missing (missing_file) or unreadable (environment) file throws Error naming it.
std::string read_text_file(const std::filesystem::path& path);
std::vector<std::uint8_t> read_binary_file(const std::filesystem::path& path);

// Writes `bytes` to `path` through a temporary file in the same folder, renamed when complete; a
// failed write (full disk, file size limit, read-only folder) throws Error (kind environment) naming
// `path` and leaves neither the temporary nor a file at `path`.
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

// Creates `dir` (and parents) and checks that a file can be written in it (by creating and removing
// one, which is what counts for root and on read-only mounts); throws Error otherwise.
void ensure_output_dir(const std::filesystem::path& dir);

// The folder a file is written in: its parent, or "." for a bare name.
std::filesystem::path folder_of(const std::filesystem::path& file);

// An advisory lock (flock) that one holder at a time has on an output: `lock_file` is created if
// needed, holds the owner's PID while locked, and is removed on release (the kernel releases the lock
// of a killed process; a stale file left behind locks nothing). Anyone else asking for it, another
// process or a second OutputLock in this one, gets at once Error (kind environment) "<what>: in use by
// another ragruss process (PID n, lock file ...): wait for it to end or write elsewhere". Not
// inherited by exec'd children (O_CLOEXEC); a child forked without exec never releases it.
class OutputLock {
 public:
  OutputLock(std::filesystem::path lock_file, std::string what);
  ~OutputLock();
  OutputLock(const OutputLock&) = delete;
  OutputLock& operator=(const OutputLock&) = delete;

  // The lock file of an output folder: <dir>/.ragruss.lock (a dot file: not hashed as an output).
  static std::filesystem::path folder_lock_file(const std::filesystem::path& dir);

 private:
  std::filesystem::path path_;  // absolute
  int fd_ = -1;
  int owner_pid_ = 0;
};

// SHA-256 as lowercase hex.
std::string sha256_hex(std::string_view bytes);
std::string sha256_file(const std::filesystem::path& path);

}  // namespace ragruss
