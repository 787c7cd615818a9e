#pragma once
// Strict YAML -> options struct mapping, in one place.
//
// An options struct declares its fields once:
//
//   struct ProbeOptions {
//     double depth_mm = 40.0;  // imaging depth, mm, > 0
//     int pixels = 224;        // image side, px, [8, 4096]
//     template <class V> void fields(V& v) {
//       v("depth_mm", depth_mm, config::positive());
//       v("pixels", pixels, config::between(8, 4096));
//     }
//   };
//
// config::read(doc, options) fills it from YAML with in-class defaults for absent keys; unknown keys,
// wrong types, missing required values and out-of-range values throw ragruss::Error naming the file
// (or the --set override) and the key path:
//   configs/probe/linear.yaml: probe.depth_mm: expected a number, got "deep"
// config::to_yaml(options) writes the resolved values back (every run saves them).
// Supported member types: bool, integers, floating point, std::string, std::vector<T>, std::array<T,N>,
// std::map<std::string, T> and nested structs that declare fields(). A struct may also declare
// `void validate() const` for cross-field checks (throw ragruss::Error with a key path message).
#include <yaml-cpp/yaml.h>

#include <array>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <map>
#include <string>
#include <type_traits>
#include <vector>

#include "ragruss/core/error.h"

namespace ragruss::config {

// A YAML tree with its origin: the file it came from and which keys --set replaced.
struct Document {
  YAML::Node root;
  std::string file;                                // "" when built from defaults only
  std::map<std::string, std::string> set_sources;  // key path -> "--set key=value"

  // Names the origin of the value at key_path: "--set a.b=1" or the file ("<defaults>" if none).
  std::string where(const std::string& key_path) const;
};

// Parses a YAML file; syntax errors name the file and line.
Document load_file(const std::filesystem::path& file);
// A document from YAML text (tests, embedded defaults); `label` stands in for the file name.
Document load_string(const std::string& yaml_text, const std::string& label);
// Empty mapping: every option keeps its default.
Document empty_document(const std::string& label = "");

// Applies "a.b.c=value" (value parsed as YAML: numbers, strings, [lists]). Bad syntax throws.
void apply_set(Document& doc, const std::string& assignment);
// Applies each assignment in order (later ones win).
void apply_sets(Document& doc, const std::vector<std::string>& assignments);

// The one config path of a step: `file` (empty: no file, every option at its default) with each
// `--set` assignment of `sets` applied in order. Errors name the file (load_file) or the --set.
Document load_document(const std::filesystem::path& file, const std::vector<std::string>& sets = {});

// Selects the sub-tree at `key` (a top-level section); keeps origin information.
Document section(const Document& doc, const std::string& key);

// Writes YAML atomically.
void write_yaml(const std::filesystem::path& path, const YAML::Node& node);

// ---- field checks --------------------------------------------------------------------------
struct Range {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  bool min_exclusive = false;
  bool max_exclusive = false;
};
inline Range positive() { return Range{0.0, std::numeric_limits<double>::infinity(), true, false}; }
inline Range non_negative() { return Range{0.0, std::numeric_limits<double>::infinity(), false, false}; }
inline Range between(double lo, double hi) { return Range{lo, hi, false, false}; }
inline Range at_least(double lo) { return Range{lo, std::numeric_limits<double>::infinity(), false, false}; }
inline Range unit_interval() { return between(0.0, 1.0); }
struct OneOf {
  std::vector<std::string> values;
};
inline OneOf one_of(std::vector<std::string> values) { return OneOf{std::move(values)}; }
struct Required {};
inline constexpr Required required{};

// ---- implementation ------------------------------------------------------------------------
namespace detail {

std::string describe(const YAML::Node& node);  // short quoted rendering for messages
std::string join_path(const std::string& parent, const std::string& key);
std::string range_text(const Range& r);
[[noreturn]] void fail(const Document& doc, const std::string& path, const std::string& message);

template <class T, class = void>
struct has_fields : std::false_type {};
struct ProbeVisitor {
  template <class... A>
  void operator()(A&&...) {}
};
template <class T>
struct has_fields<T, std::void_t<decltype(std::declval<T&>().fields(std::declval<ProbeVisitor&>()))>> : std::true_type {
};
template <class T, class = void>
struct has_validate : std::false_type {};
template <class T>
struct has_validate<T, std::void_t<decltype(std::declval<const T&>().validate())>> : std::true_type {};

template <class T>
struct is_vector : std::false_type {};
template <class T, class A>
struct is_vector<std::vector<T, A>> : std::true_type {};
template <class T>
struct is_array : std::false_type {};
template <class T, std::size_t N>
struct is_array<std::array<T, N>> : std::true_type {};
template <class T>
struct is_map : std::false_type {};
template <class T>
struct is_map<std::map<std::string, T>> : std::true_type {};

bool parse_double(const std::string& text, double& out);
bool parse_int(const std::string& text, long long& out);
bool parse_bool(const std::string& text, bool& out);

class Reader;
template <class T>
void read_value(const Document& doc, const YAML::Node& node, const std::string& path, T& out);

template <class T>
void read_struct(const Document& doc, const YAML::Node& node, const std::string& path, T& out);

class Reader {
 public:
  Reader(const Document& doc, const YAML::Node& node, std::string path)
      : doc_(doc), node_(node), path_(std::move(path)) {}

  template <class T, class... Checks>
  void operator()(const char* key, T& member, const Checks&... checks) {
    known_.push_back(key);
    const std::string path = join_path(path_, key);
    YAML::Node child = node_[key];
    if (!child.IsDefined() || child.IsNull()) {
      if ((std::is_same_v<Checks, Required> || ...)) fail(doc_, path, "required value is missing");
      if constexpr (sizeof...(Checks) > 0) (check(path, member, checks), ...);
      return;
    }
    read_value(doc_, child, path, member);
    (check(path, member, checks), ...);
  }

  // After fields(): every key in the mapping must have been declared.
  void reject_unknown() const;

 private:
  template <class T>
  void check(const std::string& path, const T& value, const Range& r) const {
    if constexpr (std::is_arithmetic_v<T>) {
      const double x = static_cast<double>(value);
      const bool ok =
          std::isfinite(x) && (r.min_exclusive ? x > r.min : x >= r.min) && (r.max_exclusive ? x < r.max : x <= r.max);
      if (!ok) {
        std::ostringstream os;
        os << "value " << x << " is out of range: expected " << range_text(r);
        fail(doc_, path, os.str());
      }
    } else if constexpr (is_vector<T>::value || is_array<T>::value) {
      for (std::size_t i = 0; i < value.size(); ++i) check(path + "[" + std::to_string(i) + "]", value[i], r);
    }
  }
  template <class T>
  void check(const std::string& path, const T& value, const OneOf& o) const {
    if constexpr (std::is_same_v<T, std::string>) {
      for (const auto& v : o.values)
        if (v == value) return;
      std::string list;
      for (const auto& v : o.values) list += (list.empty() ? "" : ", ") + v;
      fail(doc_, path, "\"" + value + "\" is not one of: " + list);
    }
  }
  template <class T>
  void check(const std::string&, const T&, const Required&) const {}

  const Document& doc_;
  YAML::Node node_;
  std::string path_;
  std::vector<std::string> known_;
};

template <class T>
void read_struct(const Document& doc, const YAML::Node& node, const std::string& path, T& out) {
  if (!node.IsMap()) fail(doc, path.empty() ? "(top level)" : path, "expected a mapping, got " + describe(node));
  Reader reader(doc, node, path);
  out.fields(reader);
  reader.reject_unknown();
  if constexpr (has_validate<T>::value) {
    try {
      out.validate();
    } catch (const Error& e) {
      throw Error(doc.where(path) + ": " + e.what(), e.kind());
    }
  }
}

template <class T>
void read_value(const Document& doc, const YAML::Node& node, const std::string& path, T& out) {
  if constexpr (std::is_same_v<T, bool>) {
    if (!node.IsScalar() || !parse_bool(node.Scalar(), out))
      fail(doc, path, "expected true or false, got " + describe(node));
  } else if constexpr (std::is_integral_v<T>) {
    long long v = 0;
    if (!node.IsScalar() || !parse_int(node.Scalar(), v)) fail(doc, path, "expected an integer, got " + describe(node));
    if (v < static_cast<long long>(std::numeric_limits<T>::min()) ||
        (v > 0 && static_cast<unsigned long long>(v) > static_cast<unsigned long long>(std::numeric_limits<T>::max())))
      fail(doc, path, "integer " + node.Scalar() + " does not fit");
    out = static_cast<T>(v);
  } else if constexpr (std::is_floating_point_v<T>) {
    double v = 0;
    if (!node.IsScalar() || !parse_double(node.Scalar(), v))
      fail(doc, path, "expected a number, got " + describe(node));
    out = static_cast<T>(v);
  } else if constexpr (std::is_same_v<T, std::string>) {
    if (!node.IsScalar()) fail(doc, path, "expected a string, got " + describe(node));
    out = node.Scalar();
  } else if constexpr (is_vector<T>::value) {
    if (!node.IsSequence()) fail(doc, path, "expected a list, got " + describe(node));
    T result(node.size());
    for (std::size_t i = 0; i < node.size(); ++i)
      read_value(doc, node[i], path + "[" + std::to_string(i) + "]", result[i]);
    out = std::move(result);
  } else if constexpr (is_array<T>::value) {
    if (!node.IsSequence() || node.size() != out.size())
      fail(doc, path, "expected a list of " + std::to_string(out.size()) + " values, got " + describe(node));
    for (std::size_t i = 0; i < out.size(); ++i) read_value(doc, node[i], path + "[" + std::to_string(i) + "]", out[i]);
  } else if constexpr (is_map<T>::value) {
    if (!node.IsMap()) fail(doc, path, "expected a mapping, got " + describe(node));
    T result;
    for (const auto& kv : node) {
      const std::string key = kv.first.Scalar();
      read_value(doc, kv.second, join_path(path, key), result[key]);
    }
    out = std::move(result);
  } else if constexpr (has_fields<T>::value) {
    read_struct(doc, node, path, out);
  } else {
    static_assert(has_fields<T>::value, "config::read: unsupported member type");
  }
}

class Writer {
 public:
  explicit Writer(YAML::Node& node) : node_(node) {}
  template <class T, class... Checks>
  void operator()(const char* key, T& member, const Checks&...) {
    node_[key] = to_node(member);
  }
  template <class T>
  static YAML::Node to_node(const T& v) {
    if constexpr (std::is_same_v<T, bool> || std::is_arithmetic_v<T> || std::is_same_v<T, std::string>) {
      return YAML::Node(v);
    } else if constexpr (is_vector<T>::value || is_array<T>::value) {
      YAML::Node seq(YAML::NodeType::Sequence);
      for (const auto& x : v) seq.push_back(to_node(x));
      return seq;
    } else if constexpr (is_map<T>::value) {
      YAML::Node map(YAML::NodeType::Map);
      for (const auto& [k, x] : v) map[k] = to_node(x);
      return map;
    } else {
      YAML::Node map(YAML::NodeType::Map);
      Writer w(map);
      const_cast<T&>(v).fields(w);
      return map;
    }
  }

 private:
  YAML::Node& node_;
};

}  // namespace detail

// Fills `options` from the whole document (its root must be a mapping or empty).
template <class T>
void read(const Document& doc, T& options) {
  if (!doc.root.IsDefined() || doc.root.IsNull()) {
    YAML::Node empty(YAML::NodeType::Map);
    detail::read_struct(doc, empty, "", options);
    return;
  }
  detail::read_struct(doc, doc.root, "", options);
}

// Convenience: defaults <- file (if non-empty) <- each --set assignment.
template <class T>
T load(const std::filesystem::path& file, const std::vector<std::string>& sets = {}) {
  T options;
  read(load_document(file, sets), options);
  return options;
}

template <class T>
YAML::Node to_yaml(const T& options) {
  return detail::Writer::to_node(options);
}

}  // namespace ragruss::config
