#include "dtypes.h"

#include <array>
#include <utility>

#include "ragruss/core/error.h"

namespace ragruss::checkpoint::detail {

namespace {
// The dtypes libtorch can hold; the others of the format (U16, U32, U64, F8_*) are rejected.
const std::array<std::pair<const char*, at::ScalarType>, 10> kSafetensorsDtypes = {{
    {"F64", at::kDouble},
    {"F32", at::kFloat},
    {"F16", at::kHalf},
    {"BF16", at::kBFloat16},
    {"I64", at::kLong},
    {"I32", at::kInt},
    {"I16", at::kShort},
    {"I8", at::kChar},
    {"U8", at::kByte},
    {"BOOL", at::kBool},
}};

std::string supported_list() {
  std::string s;
  for (const auto& [n, t] : kSafetensorsDtypes) s += (s.empty() ? "" : ", ") + std::string(n);
  return s;
}
}  // namespace

at::ScalarType dtype_from_safetensors(const std::string& name, const std::string& tensor) {
  for (const auto& [n, t] : kSafetensorsDtypes)
    if (name == n) return t;
  RAGRUSS_FAIL("tensor '" << tensor << "': unsupported dtype '" << name << "' (supported: " << supported_list() << ")");
}

std::string dtype_to_safetensors(at::ScalarType dtype, const std::string& tensor) {
  for (const auto& [n, t] : kSafetensorsDtypes)
    if (dtype == t) return n;
  RAGRUSS_FAIL("tensor '" << tensor << "': dtype " << c10::toString(dtype)
                          << " cannot be written to safetensors (supported: " << supported_list() << ")");
}

}  // namespace ragruss::checkpoint::detail
