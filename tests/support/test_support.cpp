#include "support/test_support.h"

#include <unistd.h>

#include <array>
#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <stdexcept>

#include "ragruss/core/error.h"

namespace fs = std::filesystem;

namespace ragruss::test {

TempDir::TempDir() {
  static std::atomic<int> counter{0};
  path_ = fs::temp_directory_path() / ("ragruss_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
  fs::remove_all(path_);
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  if (!std::getenv("RAGRUSS_KEEP_TEST_DIRS")) fs::remove_all(path_, ec);
}

fs::path source_dir() {
  if (const char* s = std::getenv("RAGRUSS_SOURCE_DIR")) return s;
  return fs::current_path();
}

fs::path shared_path(const std::string& relative) {
  for (const fs::path& base : {source_dir() / ".." / "shared", source_dir() / "shared"}) {
    const fs::path p = base / relative;
    if (fs::exists(p)) return fs::canonical(p);
  }
  return {};
}

CommandResult run_shell(const std::string& command_line) {
  CommandResult r;
  FILE* pipe = ::popen((command_line + " 2>&1").c_str(), "r");
  if (!pipe) throw std::runtime_error("popen failed: " + command_line);
  std::array<char, 4096> buf;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), pipe)) > 0) r.output.append(buf.data(), n);
  const int status = ::pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return r;
}

CommandResult run_ragruss(const std::string& args) {
  const char* bin = std::getenv("RAGRUSS_BINARY");
  if (!bin) throw std::runtime_error("RAGRUSS_BINARY not set (run tests through ctest)");
  return run_shell(std::string("'") + bin + "' " + args);
}

bool python_has(const std::string& module) {
  if (!fs::exists("/usr/bin/python3")) return false;
  return run_shell("/usr/bin/python3 -c 'import " + module + "'").exit_code == 0;
}

void write_text(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << text;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace ragruss::test
