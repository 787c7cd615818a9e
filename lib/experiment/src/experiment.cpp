#include "ragruss/experiment/experiment.h"

#include <algorithm>
#include <functional>
#include <regex>
#include <set>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/resources.h"

namespace fs = std::filesystem;

namespace ragruss::experiment {

namespace {

using config::Document;
using config::detail::describe;
using config::detail::join_path;

// Step and parameter names: what a --set key path can address.
const std::regex& name_re() {
  static const std::regex re("[A-Za-z_][A-Za-z0-9_]*");
  return re;
}

// ${...} occurrences: (begin, length, inner text). An unterminated ${ is an error.
struct RefMatch {
  std::size_t begin, length;
  std::string inner;
};
std::vector<RefMatch> find_refs(const std::string& text, const std::function<void(const std::string&)>& bad) {
  std::vector<RefMatch> out;
  for (std::size_t i = text.find("${"); i != std::string::npos; i = text.find("${", i)) {
    const std::size_t close = text.find('}', i + 2);
    if (close == std::string::npos) bad("unterminated ${ in \"" + text + "\"");
    out.push_back({i, close + 1 - i, text.substr(i + 2, close - i - 2)});
    i = close + 1;
  }
  return out;
}

// A manifest key path: names joined by '.'.
const std::regex& field_re() {
  static const std::regex re("[A-Za-z0-9_]+(\\.[A-Za-z0-9_]+)*");
  return re;
}

class Parser {
 public:
  Parser(Document doc, const CommandTable& commands) : doc_(std::move(doc)), commands_(commands) {}

  // The origin of key_path: the --set that wrote it or one below it (a --set of a key the file lacks
  // creates its parents), else the file.
  [[noreturn]] void fail_at(const std::string& path, const std::string& message,
                            ErrorKind kind = ErrorKind::bad_input) const {
    std::string origin = doc_.where(path);
    if (origin.rfind("--set", 0) != 0)
      for (const auto& [key, source] : doc_.set_sources)
        if (key.rfind(path + ".", 0) == 0 && !in_file(path)) origin = source;
    throw Error(origin + ": " + path + ": " + message, kind);
  }

  void check_keys(const YAML::Node& node, const std::string& path, const std::vector<std::string>& known) const {
    for (const auto& kv : node) {
      const std::string key = kv.first.Scalar();
      if (std::find(known.begin(), known.end(), key) != known.end()) continue;
      std::string list;
      for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
      fail_at(join_path(path, key), "unknown key (known keys here: " + list + ")");
    }
  }

  std::string scalar(const YAML::Node& node, const std::string& path) const {
    if (!node.IsScalar()) fail_at(path, "expected a string, got " + describe(node));
    return node.Scalar();
  }

  // Whether key_path exists in the file as written (before --set).
  bool in_file(const std::string& key_path) const {
    YAML::Node n = file_root_;
    std::size_t pos = 0;
    while (pos <= key_path.size()) {
      const std::size_t dot = key_path.find('.', pos);
      const std::string part = key_path.substr(pos, dot == std::string::npos ? std::string::npos : dot - pos);
      if (!n.IsMap() || !n[part].IsDefined()) return false;
      n.reset(n[part]);
      if (dot == std::string::npos) break;
      pos = dot + 1;
    }
    return true;
  }

  Experiment parse() {
    const YAML::Node& root = doc_.root;
    check_keys(root, "", {"format", "format_version", "name", "description", "params", "steps"});
    Experiment e;
    e.file = doc_.file;
    e.resolved = YAML::Clone(root);
    const YAML::Node format = root["format"];
    if (!format.IsDefined() || format.IsNull())
      fail_at("format", "required value is missing (format: " + std::string(kFormat) + ")");
    if (scalar(format, "format") != kFormat)
      fail_at("format", "\"" + format.Scalar() + "\" is not an experiment file (expected format: " + kFormat + ")");
    const YAML::Node version = root["format_version"];
    if (!version.IsDefined() || version.IsNull() || !version.IsScalar() ||
        version.Scalar() != std::to_string(kFormatVersion))
      fail_at("format_version", "expected " + std::to_string(kFormatVersion) + ", got " + describe(version) +
                                    " (this ragruss reads experiment files of format_version " +
                                    std::to_string(kFormatVersion) + ")");
    const YAML::Node name = root["name"];
    if (!name.IsDefined() || name.IsNull())
      fail_at("name", "required value is missing (the folder under the runs folder)");
    e.name = scalar(name, "name");
    static const std::regex folder_re("[A-Za-z0-9_][A-Za-z0-9_.-]*");
    if (!std::regex_match(e.name, folder_re) || e.name.find("..") != std::string::npos)
      fail_at("name", "\"" + e.name + "\" is not a folder name (letters, digits, _ . -)");
    if (root["description"].IsDefined() && !root["description"].IsNull())
      e.description = scalar(root["description"], "description");

    const YAML::Node params = root["params"];
    if (params.IsDefined() && !params.IsNull()) {
      if (!params.IsMap()) fail_at("params", "expected a mapping of names to values, got " + describe(params));
      for (const auto& kv : params) {
        const std::string key = kv.first.Scalar();
        const std::string path = join_path("params", key);
        if (!std::regex_match(key, name_re())) fail_at(path, "a parameter name is letters, digits and _");
        if (!kv.second.IsScalar()) fail_at(path, "expected a single value, got " + describe(kv.second));
        e.params[key] = kv.second.Scalar();
      }
    }
    params_ = &e.params;

    const YAML::Node steps = root["steps"];
    if (!steps.IsDefined() || steps.IsNull())
      fail_at("steps", "required value is missing (a mapping of step names to steps)");
    if (!steps.IsMap())
      fail_at("steps", "expected a mapping of step names to steps (in run order), got " + describe(steps));
    std::set<std::string> seen;
    for (const auto& kv : steps) {
      const std::string step_name = kv.first.Scalar();
      const std::string path = join_path("steps", step_name);
      if (!std::regex_match(step_name, name_re()))
        fail_at(path, "a step name is letters, digits and _ (so --set steps.<name>... can address it)");
      if (!seen.insert(step_name).second) fail_at(path, "a second step of this name");
      e.steps.push_back(parse_step(step_name, kv.second, path));
    }
    if (e.steps.empty()) fail_at("steps", "no steps");
    check_references(e);
    return e;
  }

 private:
  // ${params.x} substituted; step references kept and recorded.
  std::string value_text(const std::string& raw, const std::string& path, Step& step) {
    std::string out;
    std::size_t pos = 0;
    const auto refs = find_refs(raw, [&](const std::string& m) { fail_at(path, m); });
    for (const auto& r : refs) {
      out += raw.substr(pos, r.begin - pos);
      pos = r.begin + r.length;
      if (r.inner.rfind("params.", 0) == 0) {
        const std::string p = r.inner.substr(7);
        const auto it = params_->find(p);
        if (it == params_->end()) {
          std::string list;
          for (const auto& [k, v] : *params_) list += (list.empty() ? "" : ", ") + k;
          fail_at(path, "${" + r.inner + "}: no parameter named \"" + p +
                            "\" (params: " + (list.empty() ? "none" : list) + ")");
        }
        out += it->second;
        continue;
      }
      const Reference ref = split_reference(r.inner);
      if (!std::regex_match(ref.step, name_re()) || (ref.has_field && !std::regex_match(ref.field, field_re())))
        fail_at(path, "${" + r.inner + "}: expected ${step}, ${step:key.path} or ${params.name}");
      if (std::find(step.inputs.begin(), step.inputs.end(), ref.step) == step.inputs.end())
        step.inputs.push_back(ref.step);
      ref_paths_[step.name].emplace_back(ref.step, path);
      out += "${" + r.inner + "}";
    }
    out += raw.substr(pos);
    return out;
  }

  // A --set value as YAML text; scalars keep their text, quoted ones stay quoted.
  std::string set_value_text(const YAML::Node& node, const std::string& path, Step& step) {
    if (node.IsScalar()) {
      std::string v = value_text(node.Scalar(), path, step);
      if (node.Tag() == "!") {  // quoted in the file: keep it a string for the child's YAML parser
        YAML::Emitter em;
        em << YAML::DoubleQuoted << v;
        return em.c_str();
      }
      return v;
    }
    if (node.IsSequence()) {
      YAML::Node copy(YAML::NodeType::Sequence);
      for (std::size_t i = 0; i < node.size(); ++i) {
        const std::string p = path + "[" + std::to_string(i) + "]";
        if (!node[i].IsScalar()) fail_at(p, "expected a single value, got " + describe(node[i]));
        copy.push_back(value_text(node[i].Scalar(), p, step));
      }
      YAML::Emitter em;
      em << YAML::Flow << copy;
      return em.c_str();
    }
    fail_at(path, "expected a value or a list, got " + describe(node));
  }

  void flatten_sets(const YAML::Node& node, const std::string& key, const std::string& path, Step& step) {
    if (node.IsMap()) {
      for (const auto& kv : node) {
        const std::string k = kv.first.Scalar();
        flatten_sets(kv.second, key.empty() ? k : key + "." + k, join_path(path, k), step);
      }
      return;
    }
    StepSet s{key, set_value_text(node, path, step), path};
    // The same key twice (a flat key in the file, a nested --set of it): the --set one wins.
    for (auto& existing : step.sets) {
      if (existing.key != key) continue;
      if (doc_.where(path).rfind("--set", 0) == 0 || doc_.where(existing.key_path).rfind("--set", 0) != 0) existing = s;
      return;
    }
    step.sets.push_back(std::move(s));
  }

  Step parse_step(const std::string& name, const YAML::Node& node, const std::string& path) {
    Step step;
    step.name = name;
    if (!node.IsMap())
      fail_at(path, "expected a mapping (command, config, set, args, out; or path), got " + describe(node));
    bool has_command = node["command"].IsDefined() && !node["command"].IsNull();
    const bool has_path = node["path"].IsDefined() && !node["path"].IsNull();
    // --set steps.<name>.path=DIR replaces a command step by existing data (real volumes).
    const bool path_by_set = has_path && has_command && doc_.where(join_path(path, "path")).rfind("--set", 0) == 0;
    if (path_by_set) has_command = false;
    if (!has_command && !has_path) {
      if (!in_file(path)) fail_at(path, "no step named \"" + name + "\" in " + doc_.file);
      check_keys(node, path, {"command", "path", "description", "config", "set", "args", "out", "manifest"});
    }
    if (has_command == has_path)
      fail_at(path, has_command ? "give either command or path, not both"
                                : "missing command (a ragruss subcommand) or path (an existing file or folder)");
    if (has_path) {
      if (!path_by_set) check_keys(node, path, {"path", "description"});
      const std::string p = join_path(path, "path");
      step.path = value_text(scalar(node["path"], p), p, step);
      if (!step.inputs.empty()) fail_at(p, "a path step cannot refer to other steps");
      if (!fs::exists(step.path)) fail_at(p, "no such file or folder: " + step.path.string(), ErrorKind::missing_file);
      return step;
    }
    check_keys(node, path, {"command", "description", "config", "set", "args", "out", "manifest"});
    const std::string cp = join_path(path, "command");
    step.command = scalar(node["command"], cp);
    if (step.command == "run") fail_at(cp, "a step cannot be `run` itself");
    const std::map<std::string, bool>* flags = nullptr;
    if (!commands_.empty()) {
      const auto it = commands_.find(step.command);
      if (it == commands_.end()) {
        std::string list;
        for (const auto& [c, f] : commands_)
          if (c != "run") list += (list.empty() ? "" : ", ") + c;
        fail_at(cp, "unknown ragruss command \"" + step.command + "\" (commands: " + list + ")");
      }
      flags = &it->second;
      if (!flags->count("out"))
        fail_at(cp, "ragruss " + step.command + " takes no --out folder, so it cannot be an experiment step");
    }

    if (node["config"].IsDefined() && !node["config"].IsNull()) {
      const std::string p = join_path(path, "config");
      step.config = value_text(scalar(node["config"], p), p, step);
      if (!step.inputs.empty()) fail_at(p, "a config file is a shipped or user file, not a step's output");
      try {
        step.config_file = resolve_path(step.config);
      } catch (const Error&) {
        fail_at(p, "no such file: " + step.config, ErrorKind::missing_file);
      }
      if (!fs::is_regular_file(step.config_file)) fail_at(p, step.config + " is not a file");
    }
    if (node["out"].IsDefined() && !node["out"].IsNull()) {
      const std::string p = join_path(path, "out");
      step.out = scalar(node["out"], p);
      const fs::path o(step.out);
      bool up = false;
      for (const auto& part : o) up = up || part == "..";
      if (o.is_absolute() || up || step.out.find("${") != std::string::npos)
        fail_at(p, "expected a name inside the step's folder (such as features.h5), got \"" + step.out + "\"");
    }
    if (node["manifest"].IsDefined() && !node["manifest"].IsNull()) {
      const std::string p = join_path(path, "manifest");
      step.manifest = scalar(node["manifest"], p);
      const fs::path m(step.manifest);
      bool up = false;
      for (const auto& part : m) up = up || part == "..";
      if (step.manifest.empty() || m.is_absolute() || up || step.manifest.find("${") != std::string::npos)
        fail_at(p,
                "expected a file inside the step's folder (such as bundle/bundle.json), got \"" + step.manifest + "\"");
    }
    const YAML::Node sets = node["set"];
    if (sets.IsDefined() && !sets.IsNull()) {
      const std::string p = join_path(path, "set");
      if (!sets.IsMap()) fail_at(p, "expected a mapping of option key paths to values, got " + describe(sets));
      flatten_sets(sets, "", p, step);
    }
    const YAML::Node args = node["args"];
    if (args.IsDefined() && !args.IsNull()) {
      const std::string ap = join_path(path, "args");
      if (!args.IsMap()) fail_at(ap, "expected a mapping of flag names to values, got " + describe(args));
      std::set<std::string> seen;
      for (const auto& kv : args) {
        const std::string key = kv.first.Scalar();
        const std::string p = join_path(ap, key);
        std::string flag = key;
        std::replace(flag.begin(), flag.end(), '_', '-');
        if (flag.rfind("-", 0) == 0) fail_at(p, "write the flag name without dashes (dataset, not --dataset)");
        if (flag == "out" || flag == "o")
          fail_at(p, "the runner gives --out (the step's folder; `out:` names a file in it)");
        if (flag == "config" || flag == "c") fail_at(p, "give the config file as the step's `config:`");
        if (flag == "set") fail_at(p, "give overrides as the step's `set:` mapping");
        if (!seen.insert(flag).second) fail_at(p, "--" + flag + " is given twice (a list repeats a flag)");
        bool takes_value = true;
        if (flags) {
          const auto it = flags->find(flag);
          if (it == flags->end()) {
            std::string list;
            for (const auto& [f, v] : *flags)
              if (f != "out" && f != "config" && f != "set" && f != "help") list += (list.empty() ? "" : ", ") + f;
            fail_at(p, "ragruss " + step.command + " has no option --" + flag + " (options: " + list + ")");
          }
          takes_value = it->second;
        }
        StepArg a;
        a.flag = flag;
        a.key_path = p;
        const YAML::Node& v = kv.second;
        bool is_bool = false, b = false;
        if (v.IsScalar() && v.Tag() != "!") is_bool = config::detail::parse_bool(v.Scalar(), b);
        if (!takes_value || (!flags && is_bool)) {
          if (!is_bool) fail_at(p, "--" + flag + " takes no value: expected true or false, got " + describe(v));
          if (!b) continue;
          a.switch_only = true;
        } else if (v.IsScalar()) {
          a.values.push_back(value_text(v.Scalar(), p, step));
        } else if (v.IsSequence()) {
          for (std::size_t i = 0; i < v.size(); ++i) {
            const std::string ip = p + "[" + std::to_string(i) + "]";
            a.values.push_back(value_text(scalar(v[i], ip), ip, step));
          }
          if (a.values.empty()) continue;
        } else {
          fail_at(p, "expected a value or a list (the flag repeated), got " + describe(v));
        }
        step.args.push_back(std::move(a));
      }
    }
    return step;
  }

  void check_references(const Experiment& e) {
    // Reaches(a, b): a refers to b, directly or through other steps (references in any direction).
    std::function<bool(const std::string&, const std::string&, std::set<std::string>&, std::vector<std::string>&)>
        reaches = [&](const std::string& a, const std::string& b, std::set<std::string>& visited,
                      std::vector<std::string>& chain) {
          if (!visited.insert(a).second) return false;
          const int i = e.find(a);
          if (i < 0) return false;
          for (const auto& in : e.steps[i].inputs) {
            chain.push_back(in);
            if (in == b || reaches(in, b, visited, chain)) return true;
            chain.pop_back();
          }
          return false;
        };
    for (std::size_t i = 0; i < e.steps.size(); ++i) {
      const Step& s = e.steps[i];
      for (const auto& [ref, path] : ref_paths_[s.name]) {
        const int j = e.find(ref);
        if (j < 0) {
          std::string list;
          for (const auto& t : e.steps) list += (list.empty() ? "" : ", ") + t.name;
          fail_at(path, "${" + ref + "}: no step named \"" + ref + "\" (steps: " + list + ")");
        }
        if (j == static_cast<int>(i))
          fail_at(path, "${" + ref + "}: a step cannot take its own output as input (cycle)");
        if (j > static_cast<int>(i)) {
          std::set<std::string> visited;
          std::vector<std::string> chain;
          if (reaches(ref, s.name, visited, chain)) {
            std::string text = s.name + " -> " + ref;
            for (const auto& c : chain) text += " -> " + c;
            fail_at(path, "${" + ref + "}: cycle: " + text);
          }
          fail_at(path, "${" + ref + "}: step \"" + ref +
                            "\" comes later in the file (steps run in file order; an input must come earlier)");
        }
      }
    }
  }

  Document doc_;
  const CommandTable& commands_;

 public:
  YAML::Node file_root_;  // the file as written (before --set)
 private:
  const std::map<std::string, std::string>* params_ = nullptr;
  std::map<std::string, std::vector<std::pair<std::string, std::string>>> ref_paths_;  // step -> (ref, key path)
};

}  // namespace

int Experiment::find(const std::string& step_name) const {
  for (std::size_t i = 0; i < steps.size(); ++i)
    if (steps[i].name == step_name) return static_cast<int>(i);
  return -1;
}

Experiment load_experiment(const fs::path& file, const std::vector<std::string>& sets, const CommandTable& commands) {
  Document doc = config::load_file(file);
  YAML::Node file_root = YAML::Clone(doc.root);  // the file as written, before the --set
  config::apply_sets(doc, sets);
  Parser parser(std::move(doc), commands);
  parser.file_root_ = file_root;
  return parser.parse();
}

Reference split_reference(const std::string& inner) {
  Reference r;
  const std::size_t colon = inner.find(':');
  r.step = inner.substr(0, colon);
  if (colon != std::string::npos) {
    r.has_field = true;
    r.field = inner.substr(colon + 1);
  }
  return r;
}

std::string resolve_references(const std::string& text, const std::function<std::string(const std::string&)>& folder_of,
                               const std::function<std::string(const std::string&, const std::string&)>& field_of) {
  std::string out;
  std::size_t pos = 0;
  for (const auto& r : find_refs(text, [](const std::string& m) { throw Error(m); })) {
    const Reference ref = split_reference(r.inner);
    std::string value;
    if (ref.has_field) {
      RAGRUSS_CHECK(field_of, "${" << r.inner << "}: a manifest value cannot be resolved here");
      value = field_of(ref.step, ref.field);
    } else {
      value = folder_of(ref.step);
    }
    out += text.substr(pos, r.begin - pos) + value;
    pos = r.begin + r.length;
  }
  return out + text.substr(pos);
}

std::vector<std::string> references_in(const std::string& text) {
  std::vector<std::string> out;
  for (const auto& r : find_refs(text, [](const std::string& m) { throw Error(m); }))
    out.push_back(split_reference(r.inner).step);
  return out;
}

}  // namespace ragruss::experiment
