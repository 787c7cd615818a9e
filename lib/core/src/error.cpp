#include "ragruss/core/error.h"

namespace ragruss::detail {

void throw_error(const std::string& message, ErrorKind kind) { throw Error(message, kind); }

void throw_internal(const char* expr, const char* file, int line, const std::string& message) {
  std::ostringstream os;
  os << "internal error (please report): " << expr << " failed at " << file << ":" << line;
  if (!message.empty()) os << ": " << message;
  throw InternalError(os.str());
}

}  // namespace ragruss::detail
