#pragma once
// Helpers shared by all tests: scratch folders, shipped paths, the ragruss binary, fixtures.
#include <filesystem>
#include <functional>
#include <string>

namespace ragruss::test {

// A fresh empty folder under the build's temp area, removed at destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

std::filesystem::path source_dir();  // repository root
// ../shared/<relative> next to the repository, or empty when absent (tests then GTEST_SKIP()).
std::filesystem::path shared_path(const std::string& relative);

struct CommandResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr together
};
// Runs the built `ragruss` with arguments (a shell-quoted string).
CommandResult run_ragruss(const std::string& args);
// Runs any shell command line.
CommandResult run_shell(const std::string& command_line);

// /usr/bin/python3 with `module` importable, for interop tests; false when absent.
bool python_has(const std::string& module);

void write_text(const std::filesystem::path& path, const std::string& text);

// The message of the ragruss::Error that `f` throws; "" when it throws none (any other exception
// propagates, failing the test).
std::string error_of(const std::function<void()>& f);

}  // namespace ragruss::test

#define RAGRUSS_REQUIRE_SHARED(var, rel)                               \
  const std::filesystem::path var = ::ragruss::test::shared_path(rel); \
  if (var.empty()) GTEST_SKIP() << "../shared/" << rel << " not present"
