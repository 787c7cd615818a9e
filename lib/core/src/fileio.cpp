#include "ragruss/core/fileio.h"

#include <fcntl.h>
#include <openssl/evp.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <memory>
#include <sstream>

#include "ragruss/core/error.h"
#include "ragruss/core/write_error.h"

namespace fs = std::filesystem;

namespace ragruss {

ErrorKind error_kind_of_errno(int err) {
  switch (err) {
    case ENOENT:
    case ENOTDIR:
      return ErrorKind::missing_file;
    case EISDIR:
    case EINVAL:
    case ENAMETOOLONG:
    case ELOOP:
      return ErrorKind::bad_input;
    default:  // EACCES, EPERM, EROFS, ENOSPC, EFBIG, EDQUOT, EIO, EMFILE, ETXTBSY, ...
      return ErrorKind::environment;
  }
}

namespace {
std::string full_disk_hint(int err) {
  if (err == ENOSPC || err == EDQUOT) return " (the disk or quota is full: free space and rerun)";
  if (err == EFBIG) return " (over the file size limit: see ulimit -f)";
  return "";
}
}  // namespace

void throw_file_error(const fs::path& path, const std::string& action, int err) {
  std::string message = path.string() + ": " + action + ": " + std::strerror(err) + full_disk_hint(err);
  if (err == ENOENT) message = path.string() + ": no such file";
  throw Error(message, error_kind_of_errno(err));
}

void throw_write_error(const std::string& what, int err) {
  if (err != 0 && error_kind_of_errno(err) == ErrorKind::environment)
    throw Error(what + ": " + std::strerror(err) + full_disk_hint(err), ErrorKind::environment);
  throw Error(what);
}

std::string read_text_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    if (!fs::exists(path)) throw Error(path.string() + ": no such file", ErrorKind::missing_file);
    throw_file_error(path, "cannot open for reading", err);
  }
  std::ostringstream os;
  os << in.rdbuf();
  if (in.bad()) throw Error(path.string() + ": read failed");
  return os.str();
}

std::vector<std::uint8_t> read_binary_file(const fs::path& path) {
  const std::string s = read_text_file(path);
  return std::vector<std::uint8_t>(s.begin(), s.end());
}

AtomicOutput::AtomicOutput(fs::path final_path) : final_path_(std::move(final_path)) {
  static std::atomic<unsigned> counter{0};
  const fs::path dir = folder_of(final_path_);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw_file_error(dir, "cannot create folder", ec.value());
  const std::string name = "." + final_path_.stem().string() + ".tmp" + std::to_string(::getpid()) + "_" +
                           std::to_string(counter++) + final_path_.extension().string();
  temp_path_ = dir / name;
}

AtomicOutput::~AtomicOutput() {
  if (!committed_) {
    std::error_code ec;
    fs::remove(temp_path_, ec);
  }
}

void AtomicOutput::commit() {
  std::error_code ec;
  if (!fs::exists(temp_path_)) throw Error(final_path_.string() + ": writer produced no output");
  fs::rename(temp_path_, final_path_, ec);
  if (ec) throw_file_error(final_path_, "cannot move output into place", ec.value());
  committed_ = true;
}

void write_file_atomic(const fs::path& path, std::string_view bytes) {
  write_atomically(path, [&](const fs::path& tmp) {
    // POSIX calls, not a stream: errno of the failing write (ENOSPC, EFBIG, EROFS) reaches the message.
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) throw_file_error(path, "cannot create", errno);
    std::size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        const int err = n < 0 ? errno : EIO;
        ::close(fd);
        throw_file_error(path, "cannot write", err);
      }
      done += static_cast<std::size_t>(n);
    }
    if (::close(fd) != 0) throw_file_error(path, "cannot write", errno);
  });
}

fs::path folder_of(const fs::path& file) { return file.has_parent_path() ? file.parent_path() : fs::path("."); }

void ensure_output_dir(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw_file_error(dir, "cannot create output folder", ec.value());
  if (!fs::is_directory(dir)) throw Error(dir.string() + ": output path exists and is not a folder");
  // Creating a file is the real test: access(W_OK) says yes to root in a chmod 555 folder but not on
  // a read-only mount, and says nothing about a full disk's inodes.
  const fs::path probe = dir / (".ragruss_write_test." + std::to_string(::getpid()));
  const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0 && errno != EEXIST) throw_file_error(dir, "output folder is not writable", errno);
  if (fd >= 0) {
    ::close(fd);
    ::unlink(probe.c_str());
  }
}

namespace {
std::string read_small(int fd) {
  char buf[64];
  const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
  std::string s(buf, n > 0 ? static_cast<std::size_t>(n) : 0);
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}
}  // namespace

fs::path OutputLock::folder_lock_file(const fs::path& dir) { return dir / ".ragruss.lock"; }

OutputLock::OutputLock(fs::path lock_file, std::string what) : path_(fs::absolute(lock_file).lexically_normal()) {
  // The holder removes the file when it is done, possibly after we opened it: a lock on an unlinked
  // file locks nothing, so check that the path still names the locked file, and retry when not.
  for (int attempt = 0;; ++attempt) {
    const int fd = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) throw_file_error(path_, "cannot create the lock file", errno);
    if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
      const int err = errno;
      const std::string pid = read_small(fd);
      ::close(fd);
      if (err == EWOULDBLOCK)
        throw Error(what + ": in use by another ragruss process (PID " + (pid.empty() ? "unknown" : pid) +
                        ", lock file " + path_.string() + "): wait for it to end or write elsewhere",
                    ErrorKind::environment);
      throw_file_error(path_, "cannot lock", err);
    }
    struct stat held {
    }, named{};
    if (::fstat(fd, &held) == 0 && ::stat(path_.c_str(), &named) == 0 && held.st_dev == named.st_dev &&
        held.st_ino == named.st_ino) {
      const std::string pid = std::to_string(::getpid()) + "\n";
      if (::ftruncate(fd, 0) != 0 || ::pwrite(fd, pid.data(), pid.size(), 0) != static_cast<ssize_t>(pid.size())) {
        const int err = errno;
        ::unlink(path_.c_str());
        ::close(fd);
        throw_file_error(path_, "cannot write the lock file", err);
      }
      fd_ = fd;
      owner_pid_ = ::getpid();
      return;
    }
    ::close(fd);
    if (attempt >= 100)
      throw Error(what + ": cannot take the lock " + path_.string() + ": it keeps being replaced",
                  ErrorKind::environment);
  }
}

OutputLock::~OutputLock() {
  if (fd_ < 0 || owner_pid_ != ::getpid()) return;
  ::unlink(path_.c_str());  // while still locked: see the constructor
  ::close(fd_);
}

namespace {
struct MdCtxDeleter {
  void operator()(EVP_MD_CTX* c) const { EVP_MD_CTX_free(c); }
};
class Sha256 {
 public:
  Sha256() : ctx_(EVP_MD_CTX_new()) {
    if (!ctx_ || EVP_DigestInit_ex(ctx_.get(), EVP_sha256(), nullptr) != 1) throw Error("SHA-256: init failed");
  }
  void update(const void* data, std::size_t n) { EVP_DigestUpdate(ctx_.get(), data, n); }
  std::string hex() {
    unsigned char md[EVP_MAX_MD_SIZE];
    unsigned int len = 0;
    EVP_DigestFinal_ex(ctx_.get(), md, &len);
    static const char* digits = "0123456789abcdef";
    std::string out;
    for (unsigned i = 0; i < len; ++i) {
      out.push_back(digits[md[i] >> 4]);
      out.push_back(digits[md[i] & 15]);
    }
    return out;
  }

 private:
  std::unique_ptr<EVP_MD_CTX, MdCtxDeleter> ctx_;
};
}  // namespace

std::string sha256_hex(std::string_view bytes) {
  Sha256 h;
  h.update(bytes.data(), bytes.size());
  return h.hex();
}

std::string sha256_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    if (!fs::exists(path)) throw Error(path.string() + ": no such file", ErrorKind::missing_file);
    throw_file_error(path, "cannot open for hashing", err);
  }
  Sha256 h;
  std::vector<char> buf(1 << 20);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    h.update(buf.data(), static_cast<std::size_t>(in.gcount()));
  }
  return h.hex();
}

}  // namespace ragruss
