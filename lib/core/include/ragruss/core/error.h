#pragma once
// Errors: ragruss::Error for bad input, bad data, missing files and a refusing system (user-facing,
// one clear line, a kind for the exit code); RAGRUSS_ASSERT for internal invariants. Layers add
// context with `with_context` when they rethrow; only main catches.
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace ragruss {

// What caused an Error, for the exit code (apps/ragruss/cli.cpp maps each kind to one code, README
// "exit codes"): bad_input (a wrong value, flag or file content), missing_file (an input file or
// folder that does not exist), environment (the system refused: a full disk, a read-only or
// unwritable folder, a permission denied, an output folder locked by another ragruss process).
enum class ErrorKind { bad_input, missing_file, environment };

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message, ErrorKind kind = ErrorKind::bad_input)
      : std::runtime_error(message), kind_(kind) {}
  ErrorKind kind() const { return kind_; }

 private:
  ErrorKind kind_;
};

// Thrown for violated internal invariants (a bug in ragruss, not in the input).
class InternalError : public std::logic_error {
 public:
  explicit InternalError(const std::string& message) : std::logic_error(message) {}
};

namespace detail {
[[noreturn]] void throw_error(const std::string& message, ErrorKind kind = ErrorKind::bad_input);
[[noreturn]] void throw_internal(const char* expr, const char* file, int line, const std::string& message);
}  // namespace detail

// Runs f(); an Error escaping it is rethrown as Error("<context>: <message>") of the same kind.
template <class F>
decltype(auto) with_context(const std::string& context, F&& f) {
  try {
    return std::forward<F>(f)();
  } catch (const Error& e) {
    throw Error(context + ": " + e.what(), e.kind());
  }
}

}  // namespace ragruss

// RAGRUSS_CHECK(cond, "message " << value): throws ragruss::Error with the streamed message.
#define RAGRUSS_CHECK(cond, msg)                               \
  do {                                                         \
    if (!(cond)) {                                             \
      std::ostringstream ragruss_check_os_;                    \
      ragruss_check_os_ << msg;                                \
      ::ragruss::detail::throw_error(ragruss_check_os_.str()); \
    }                                                          \
  } while (0)

// RAGRUSS_CHECK_FOUND(fs::exists(p), p << ": no such file"): an Error of kind missing_file.
#define RAGRUSS_CHECK_FOUND(cond, msg)                                                             \
  do {                                                                                             \
    if (!(cond)) {                                                                                 \
      std::ostringstream ragruss_check_os_;                                                        \
      ragruss_check_os_ << msg;                                                                    \
      ::ragruss::detail::throw_error(ragruss_check_os_.str(), ::ragruss::ErrorKind::missing_file); \
    }                                                                                              \
  } while (0)

// RAGRUSS_FAIL("message " << value): unconditional ragruss::Error.
#define RAGRUSS_FAIL(msg)                                    \
  do {                                                       \
    std::ostringstream ragruss_check_os_;                    \
    ragruss_check_os_ << msg;                                \
    ::ragruss::detail::throw_error(ragruss_check_os_.str()); \
  } while (0)

// RAGRUSS_ASSERT(cond): internal invariant; always on (cheap checks only).
#define RAGRUSS_ASSERT(cond)                                                       \
  do {                                                                             \
    if (!(cond)) ::ragruss::detail::throw_internal(#cond, __FILE__, __LINE__, ""); \
  } while (0)
