#pragma once
// Levelled logging to stderr and, once a run folder is open, to <run>/log.txt.
//   RAGRUSS_LOG(info, "wrote " << n << " frames");
#include <filesystem>
#include <sstream>
#include <string>

namespace ragruss::log {

enum class Level { debug = 0, info = 1, warn = 2, error = 3 };

void set_level(Level level);
Level level();
// Parses "debug|info|warn|error"; throws Error otherwise.
Level parse_level(const std::string& name);
// Also append every message to `path` (one file at a time); empty path closes it.
void set_file(const std::filesystem::path& path);
void write(Level level, const std::string& message);
inline bool enabled(Level l) { return static_cast<int>(l) >= static_cast<int>(level()); }

}  // namespace ragruss::log

#define RAGRUSS_LOG(lvl, msg)                                                   \
  do {                                                                          \
    if (::ragruss::log::enabled(::ragruss::log::Level::lvl)) {                  \
      std::ostringstream ragruss_log_os_;                                       \
      ragruss_log_os_ << msg;                                                   \
      ::ragruss::log::write(::ragruss::log::Level::lvl, ragruss_log_os_.str()); \
    }                                                                           \
  } while (0)
