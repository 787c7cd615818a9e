#pragma once
// The error of a write that another library did for us (HDF5, an image encoder), classified like
// ragruss's own file writes (core/fileio.h): a full disk is the environment's fault, not the input's.
#include <cerrno>
#include <string>

namespace ragruss {

// Throws Error "<what>" for a library write call that failed; `err` is errno read right after the
// call, with errno cleared before it (0: the library set none). The system's refusal (a full disk, a
// file size limit, EIO, a read-only file system, ...) gives kind environment, with strerror and the
// hint of throw_file_error; anything else, the default kind (bad_input).
[[noreturn]] void throw_write_error(const std::string& what, int err);

// Runs `call`, a library write that returns a negative value on failure (HDF5's herr_t), with errno
// cleared first; on failure throws as throw_write_error with the message `what()` builds.
template <class Call, class What>
void checked_write(Call&& call, What&& what) {
  errno = 0;
  if (call() < 0) {
    const int err = errno;
    throw_write_error(what(), err);
  }
}

}  // namespace ragruss
