#include "ragruss/core/resources.h"

#include <cstdlib>
#include <vector>

#include "ragruss/core/error.h"

namespace fs = std::filesystem;

namespace ragruss {

namespace {
std::vector<fs::path> roots() {
  std::vector<fs::path> out;
  if (const char* home = std::getenv("RAGRUSS_HOME")) out.emplace_back(home);
  std::error_code ec;
  fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    for (fs::path p = exe.parent_path(); !p.empty() && p != p.root_path(); p = p.parent_path()) {
      out.push_back(p);
      out.push_back(p / "share" / "ragruss");
    }
  }
  out.emplace_back(RAGRUSS_SOURCE_DIR);
  return out;
}
}  // namespace

fs::path find_resource(const std::string& relative) {
  std::string looked;
  for (const auto& root : roots()) {
    const fs::path p = root / relative;
    if (fs::exists(p)) return p;
    if (looked.size() < 400) looked += (looked.empty() ? "" : ", ") + root.string();
  }
  throw Error("cannot find shipped file " + relative + " (looked under " + looked + "; set RAGRUSS_HOME)");
}

fs::path resolve_path(const std::string& path_or_resource) {
  if (fs::exists(path_or_resource)) return path_or_resource;
  if (fs::path(path_or_resource).is_relative()) {
    try {
      return find_resource(path_or_resource);
    } catch (const Error&) {
    }
  }
  throw Error(path_or_resource + ": no such file", ErrorKind::missing_file);
}

}  // namespace ragruss
