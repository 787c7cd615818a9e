#pragma once
// Typed reads of optional JSON fields (Hugging Face config.json, preprocessor_config.json): an absent
// or null key leaves `out` as it is; a value of the wrong type is one ragruss::Error
// "<prefix><key>: expected ..., got <value>" (prefix names the file and section, e.g. "config.json: ").
#include <cstring>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <string>
#include <type_traits>

#include "ragruss/core/error.h"

namespace ragruss::json_fields {

template <class T>
void read(const nlohmann::json& j, const char* key, T& out, const std::string& prefix) {
  const auto it = j.find(key);
  if (it == j.end() || it->is_null()) return;
  if constexpr (std::is_same_v<T, bool>) {
    RAGRUSS_CHECK(it->is_boolean(), prefix << key << ": expected true or false, got " << it->dump());
  } else if constexpr (std::is_integral_v<T>) {
    RAGRUSS_CHECK(it->is_number_integer(), prefix << key << ": expected an integer, got " << it->dump());
  } else if constexpr (std::is_floating_point_v<T>) {
    RAGRUSS_CHECK(it->is_number(), prefix << key << ": expected a number, got " << it->dump());
  } else {
    static_assert(std::is_same_v<T, std::string>, "json_fields::read: bool, integer, floating point or std::string");
    RAGRUSS_CHECK(it->is_string(), prefix << key << ": expected a string, got " << it->dump());
  }
  out = it->get<T>();
}

namespace detail {
struct FieldReader {
  const nlohmann::json& j;
  const std::string& prefix;
  std::initializer_list<const char*> skip;
  template <class T, class... Checks>
  void operator()(const char* key, T& member, const Checks&...) {
    for (const char* s : skip)
      if (std::strcmp(s, key) == 0) return;
    read(j, key, member, prefix);
  }
};
}  // namespace detail

// Every field that out.fields() declares (the same declarations the YAML configs read), each with
// read() above; keys of `j` that fields() does not declare are ignored, as transformers ignores them,
// and the keys in `skip` are left to the caller. Range checks stay with the struct's validate().
template <class T>
void read_fields(const nlohmann::json& j, T& out, const std::string& prefix,
                 std::initializer_list<const char*> skip = {}) {
  detail::FieldReader reader{j, prefix, skip};
  out.fields(reader);
}

}  // namespace ragruss::json_fields
