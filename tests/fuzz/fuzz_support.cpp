#include "fuzz_support.h"

#include <unistd.h>

#include <fstream>
#include <system_error>

namespace fs = std::filesystem;

namespace ragruss::fuzz {
namespace {

void remove_scratch() {
  std::error_code ec;
  fs::remove_all(scratch_dir(), ec);
}

fs::path make_scratch() {
  std::error_code ec;
  fs::path base = fs::temp_directory_path(ec);
  if (fs::is_directory("/dev/shm", ec) && ::access("/dev/shm", W_OK) == 0) base = "/dev/shm";
  const fs::path dir = base / ("ragruss_fuzz_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir;
}

}  // namespace

const fs::path& scratch_dir() {
  static const fs::path dir = [] {
    fs::path d = make_scratch();
    std::atexit(remove_scratch);
    return d;
  }();
  return dir;
}

bool verbose() {
  static const bool v = std::getenv("RAGRUSS_FUZZ_VERBOSE") != nullptr;
  return v;
}

fs::path write_input(const std::uint8_t* data, std::size_t size, const std::string& name) {
  const fs::path p = scratch_dir() / name;
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  out.close();
  if (!out) {
    std::fprintf(stderr, "fuzz: cannot write %s\n", p.c_str());
    std::abort();
  }
  return p;
}

}  // namespace ragruss::fuzz
