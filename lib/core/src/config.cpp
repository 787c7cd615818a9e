#include "ragruss/core/config.h"

#include <fstream>
#include <regex>
#include <sstream>

#include "ragruss/core/bounded_io.h"
#include "ragruss/core/fileio.h"

namespace ragruss::config {

std::string Document::where(const std::string& key_path) const {
  // The longest --set key that is a prefix of (or equal to) key_path wins.
  std::string best_key, best_source;
  for (const auto& [key, source] : set_sources) {
    const bool prefix = key_path == key || (key_path.size() > key.size() && key_path.compare(0, key.size(), key) == 0 &&
                                            (key_path[key.size()] == '.' || key_path[key.size()] == '['));
    if (prefix && key.size() >= best_key.size()) {
      best_key = key;
      best_source = source;
    }
  }
  if (!best_source.empty()) return best_source;
  // An error at a mapping that a --set created or extended below it (--set probe.x=1 where the
  // options have no `probe`): that --set is the origin, not the file.
  if (!key_path.empty())
    for (const auto& [key, source] : set_sources)
      if (key.size() > key_path.size() && key.compare(0, key_path.size(), key_path) == 0 && key[key_path.size()] == '.')
        return source;
  return file.empty() ? std::string("<defaults>") : file;
}

Document load_string(const std::string& yaml_text, const std::string& label) {
  Document doc;
  doc.file = label;
  try {
    doc.root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    std::ostringstream os;
    os << (label.empty() ? "<text>" : label) << ": malformed YAML at line " << (e.mark.line + 1) << ", column "
       << (e.mark.column + 1) << ": " << e.msg;
    throw Error(os.str());
  }
  if (doc.root.IsNull()) doc.root = YAML::Node(YAML::NodeType::Map);
  if (!doc.root.IsMap())
    throw Error(doc.where("") + ": expected a mapping at the top level, got " + detail::describe(doc.root));
  return doc;
}

Document load_file(const std::filesystem::path& file) {
  const std::string text = read_text_file_bounded(file);
  return load_string(text, file.string());
}

Document empty_document(const std::string& label) {
  Document doc;
  doc.file = label;
  doc.root = YAML::Node(YAML::NodeType::Map);
  return doc;
}

void apply_sets(Document& doc, const std::vector<std::string>& assignments) {
  for (const auto& a : assignments) apply_set(doc, a);
}

Document load_document(const std::filesystem::path& file, const std::vector<std::string>& sets) {
  Document doc = file.empty() ? empty_document() : load_file(file);
  apply_sets(doc, sets);
  return doc;
}

void apply_set(Document& doc, const std::string& assignment) {
  const auto eq = assignment.find('=');
  const std::string origin = "--set " + assignment;
  if (eq == std::string::npos || eq == 0)
    throw Error(origin + ": expected key.path=value (for example --set probe.depth_mm=40)");
  const std::string key = assignment.substr(0, eq);
  const std::string text = assignment.substr(eq + 1);
  // Names joined by dots; a name may hold inner spaces and hyphens, as the workflow's stage names do
  // where they key a mapping (--set "label_delay_steps.Return completed=1").
  static const std::regex key_re(
      "[A-Za-z_]([A-Za-z0-9_ -]*[A-Za-z0-9_])?(\\.[A-Za-z_]([A-Za-z0-9_ -]*[A-Za-z0-9_])?)*");
  if (!std::regex_match(key, key_re))
    throw Error(origin + ": malformed key \"" + key + "\" (expected names joined by dots)");
  YAML::Node value;
  try {
    value = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw Error(origin + ": malformed value: " + e.msg);
  }
  if (!doc.root.IsDefined() || doc.root.IsNull()) doc.root = YAML::Node(YAML::NodeType::Map);
  std::vector<std::string> parts;
  std::stringstream ss(key);
  for (std::string p; std::getline(ss, p, '.');) parts.push_back(p);
  YAML::Node node = doc.root;
  std::string path;
  for (std::size_t i = 0; i + 1 < parts.size(); ++i) {
    path = detail::join_path(path, parts[i]);
    YAML::Node child = node[parts[i]];
    if (!child.IsDefined() || child.IsNull()) {
      node[parts[i]] = YAML::Node(YAML::NodeType::Map);
      child = node[parts[i]];
    } else if (!child.IsMap()) {
      throw Error(origin + ": " + path + " is not a mapping in " + doc.where(path));
    }
    node.reset(child);
  }
  node[parts.back()] = value;
  doc.set_sources[key] = origin;
}

Document section(const Document& doc, const std::string& key) {
  Document out = doc;
  YAML::Node child = doc.root[key];
  // reset() rebinds out.root; assigning to it would overwrite the node it shares with doc.root.
  if (!child.IsDefined() || child.IsNull()) {
    out.root.reset(YAML::Node(YAML::NodeType::Map));
  } else {
    out.root.reset(child);
  }
  std::map<std::string, std::string> sources;
  const std::string prefix = key + ".";
  for (const auto& [k, v] : doc.set_sources)
    if (k.compare(0, prefix.size(), prefix) == 0) sources[k.substr(prefix.size())] = v;
  out.set_sources = sources;
  if (!out.root.IsMap())
    throw Error(doc.where(key) + ": " + key + ": expected a mapping, got " + detail::describe(out.root));
  return out;
}

void write_yaml(const std::filesystem::path& path, const YAML::Node& node) {
  YAML::Emitter emitter;
  emitter << node;
  write_file_atomic(path, std::string(emitter.c_str()) + "\n");
}

namespace detail {

std::string describe(const YAML::Node& node) {
  // A missing key of a const mapping is an invalid node: Type() would throw YAML::InvalidNode.
  if (!node.IsDefined()) return "nothing";
  switch (node.Type()) {
    case YAML::NodeType::Scalar: {
      std::string s = node.Scalar();
      if (s.size() > 40) s = s.substr(0, 37) + "...";
      return "\"" + s + "\"";
    }
    case YAML::NodeType::Sequence:
      return "a list";
    case YAML::NodeType::Map:
      return "a mapping";
    case YAML::NodeType::Null:
      return "nothing";
    default:
      return "an undefined value";
  }
}

std::string join_path(const std::string& parent, const std::string& key) {
  return parent.empty() ? key : parent + "." + key;
}

std::string range_text(const Range& r) {
  std::ostringstream os;
  const bool has_min = std::isfinite(r.min), has_max = std::isfinite(r.max);
  if (has_min && has_max) {
    os << (r.min_exclusive ? "(" : "[") << r.min << ", " << r.max << (r.max_exclusive ? ")" : "]");
  } else if (has_min) {
    os << (r.min_exclusive ? "> " : ">= ") << r.min;
  } else if (has_max) {
    os << (r.max_exclusive ? "< " : "<= ") << r.max;
  } else {
    os << "a finite number";
  }
  return os.str();
}

void fail(const Document& doc, const std::string& path, const std::string& message) {
  throw Error(doc.where(path) + ": " + path + ": " + message);
}

bool parse_double(const std::string& text, double& out) {
  if (text.empty()) return false;
  const std::string t = text == ".inf" ? "inf" : text == "-.inf" ? "-inf" : text == ".nan" ? "nan" : text;
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(t.c_str(), &end);
  if (end != t.c_str() + t.size() || errno == ERANGE) return false;
  out = v;
  return true;
}

bool parse_int(const std::string& text, long long& out) {
  if (text.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  if (end == text.c_str() + text.size() && errno != ERANGE) {
    out = v;
    return true;
  }
  // Accept integral floating literals such as 1e3.
  double d = 0;
  if (parse_double(text, d) && std::isfinite(d) && std::floor(d) == d && std::fabs(d) < 9e15) {
    out = static_cast<long long>(d);
    return true;
  }
  return false;
}

bool parse_bool(const std::string& text, bool& out) {
  if (text == "true" || text == "True" || text == "TRUE" || text == "yes" || text == "on") {
    out = true;
    return true;
  }
  if (text == "false" || text == "False" || text == "FALSE" || text == "no" || text == "off") {
    out = false;
    return true;
  }
  return false;
}

void Reader::reject_unknown() const {
  for (const auto& kv : node_) {
    const std::string key = kv.first.Scalar();
    bool found = false;
    for (const auto& k : known_) found = found || k == key;
    if (!found) {
      std::string list;
      for (const auto& k : known_) list += (list.empty() ? "" : ", ") + k;
      fail(doc_, join_path(path_, key), "unknown key (known keys here: " + list + ")");
    }
  }
}

}  // namespace detail
}  // namespace ragruss::config
