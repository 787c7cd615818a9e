#include "ragruss/experiment/runner.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <iomanip>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/resources.h"
#include "ragruss/experiment/report.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace ragruss::experiment {

namespace {

constexpr const char* kRunStepFile = "run_step.json";
constexpr const char* kRunStepFormat = "ragruss.run_step";
constexpr int kRunStepVersion = 1;

std::string short_key(const std::string& key) { return key.substr(0, 12); }

bool folder_empty(const fs::path& dir) {
  std::error_code ec;
  return fs::is_directory(dir) && fs::directory_iterator(dir, ec) == fs::directory_iterator();
}

// What the runner recorded in a step folder, if anything.
struct StoredStep {
  bool exists = false;  // run_step.json present
  json record;
  bool finished = false;  // the step's manifest (manifest.json) present
};

StoredStep read_stored(const fs::path& folder, const std::string& manifest) {
  StoredStep s;
  s.finished = fs::is_regular_file(folder / manifest);
  const fs::path file = folder / kRunStepFile;
  if (!fs::exists(file)) return s;
  s.exists = true;
  try {
    s.record = json::parse(read_text_file(file));
  } catch (const json::exception& e) {
    throw Error(file.string() + ": not valid JSON (" + e.what() + "); delete the folder to redo the step");
  }
  RAGRUSS_CHECK(
      s.record.value("format", "") == kRunStepFormat && s.record.value("format_version", 0) == kRunStepVersion,
      file.string() << ": not a " << kRunStepFormat << " file of format_version " << kRunStepVersion
                    << " (written by another ragruss?); delete the folder to redo the step");
  return s;
}

// Token-level difference of two command lines, for the plan's "why".
std::string argv_difference(const std::vector<std::string>& before, const std::vector<std::string>& now) {
  std::multiset<std::string> b(before.begin(), before.end()), n(now.begin(), now.end());
  std::string added, removed;
  for (const auto& t : now) {
    auto it = b.find(t);
    if (it != b.end()) {
      b.erase(it);
    } else {
      added += (added.empty() ? "" : " ") + t;
    }
  }
  for (const auto& t : before) {
    auto it = n.find(t);
    if (it != n.end()) {
      n.erase(it);
    } else {
      removed += (removed.empty() ? "" : " ") + t;
    }
  }
  if (added.empty() && removed.empty()) return "";
  return "arguments now " + (added.empty() ? std::string("without") : "\"" + added + "\"") +
         (removed.empty() ? std::string("") : ", before \"" + removed + "\"");
}

std::string json_map_difference(const json& before, const json& now, const std::string& what) {
  std::string out;
  for (const auto& [k, v] : now.items())
    if (!before.contains(k) || before[k] != v) out += (out.empty() ? "" : ", ") + k;
  for (const auto& [k, v] : before.items())
    if (!now.contains(k)) out += (out.empty() ? "" : ", ") + k + " (gone)";
  return out.empty() ? "" : what + " " + out + " changed";
}

class Runner {
 public:
  explicit Runner(const ExperimentRequest& r) : req_(r), out_(r.out ? *r.out : std::cout) {}

  ExperimentSummary run() {
    const auto t0 = std::chrono::steady_clock::now();
    RAGRUSS_CHECK(!req_.binary.empty(), "run_experiment: no ragruss binary given");
    const fs::path file = resolve_path(req_.experiment_file.string());  // a path, or a shipped experiments/*.yaml
    exp_ = load_experiment(file, req_.sets, req_.commands);
    file_id_ = fs::weakly_canonical(fs::absolute(file)).string();
    dir_ = req_.runs_dir / exp_.name;
    select();
    check_folders();
    plan();
    print_plan();
    ExperimentSummary summary;
    summary.name = exp_.name;
    summary.dir = dir_;
    if (!req_.dry_run) {
      fs::create_directories(dir_);
      // One `ragruss run` per experiment folder at a time (each step also locks its own folder).
      const OutputLock lock(dir_ / ".run.lock", "experiment folder " + dir_.string());
      config::write_yaml(dir_ / "experiment.yaml", exp_.resolved);
      try {
        execute();
      } catch (const std::exception& e) {
        write_summary(t0);
        out_ << "report (as far as the run went): " << report(e.what()).string() << "\n";
        throw;
      }
      write_summary(t0);
    }
    summary.steps = outcomes_;
    for (const auto& o : outcomes_) {
      summary.ran += o.action == StepAction::kRun;
      summary.skipped += o.action == StepAction::kSkip;
    }
    summary.seconds = seconds_since(t0);
    if (req_.dry_run) {
      out_ << "dry run: nothing was run or written\n";
    } else {
      print_timings(summary);
      const fs::path report_file = report("");
      out_ << "report: " << report_file.string() << "\n";
    }
    return summary;
  }

 private:
  static double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }

  fs::path folder(const Step& s) const { return s.is_path() ? s.path : dir_ / s.name; }
  fs::path manifest_file(const Step& s) const { return folder(s) / s.manifest; }

  // ${step:key.path}: a value of the step's manifest.json (a list joined by ",").
  std::string manifest_field(const std::string& step, const std::string& field) const {
    const std::string ref = "${" + step + ":" + field + "}";
    const fs::path file = manifest_file(exp_.steps[exp_.find(step)]);
    RAGRUSS_CHECK_FOUND(fs::is_regular_file(file), ref << ": " << file.string() << " does not exist");
    json node;
    try {
      node = json::parse(read_text_file(file));
    } catch (const json::exception& e) {
      RAGRUSS_FAIL(ref << ": " << file.string() << " is not valid JSON (" << e.what() << ")");
    }
    std::string walked;
    for (std::size_t pos = 0; pos <= field.size();) {
      const std::size_t dot = std::min(field.find('.', pos), field.size());
      const std::string part = field.substr(pos, dot - pos);
      walked += (walked.empty() ? "" : ".") + part;
      RAGRUSS_CHECK(node.is_object() && node.contains(part), ref << ": " << file.string() << " has no " << walked);
      json next = node[part];
      node = std::move(next);
      pos = dot + 1;
    }
    auto scalar = [&](const json& v) -> std::string {
      if (v.is_string()) return v.get<std::string>();
      RAGRUSS_CHECK(v.is_number() || v.is_boolean(),
                    ref << ": " << file.string() << ": " << field << " is not a scalar or a list of scalars");
      return v.dump();
    };
    if (!node.is_array()) return scalar(node);
    std::string out;
    for (const auto& v : node) out += (out.empty() ? "" : ",") + scalar(v);
    return out;
  }

  // The `ragruss run` command line that repeats this run over every step.
  std::string reproduce_command() const {
    auto q = [](const std::string& s) {
      if (!s.empty() && s.find_first_of(" \t'\"$`\\;&|<>()*?[]{}!#~") == std::string::npos) return s;
      std::string out = "'";
      for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
      return out + "'";
    };
    std::string cmd = "ragruss run " + q(req_.experiment_file.string());
    for (const auto& s : req_.sets) cmd += " --set " + q(s);
    if (req_.runs_dir != "runs") cmd += " --runs-dir " + q(req_.runs_dir.string());
    for (const auto& f : req_.child_flags) cmd += " " + q(f);
    return cmd;
  }

  // Output of `ragruss info` of the binary the steps ran ("" if it cannot be run).
  std::string binary_info() const {
    std::string cmd = "'" + req_.binary.string() + "' info";
    for (std::size_t i = 0; i + 1 < req_.child_flags.size(); ++i)
      if (req_.child_flags[i] == "--threads") cmd += " --threads " + req_.child_flags[i + 1];  // the steps' threads
    cmd += " 2>/dev/null";
    FILE* p = ::popen(cmd.c_str(), "r");
    if (!p) return "";
    std::string text;
    char buf[4096];
    for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) text.append(buf, n);
    ::pclose(p);
    return text;
  }

  // report.md of the run as far as it went (error: why it stopped, "" when it finished).
  fs::path report(const std::string& error) const {
    ReportRequest r;
    r.experiment_name = exp_.name;
    r.experiment_file = req_.experiment_file.string();
    r.dir = dir_;
    r.steps = outcomes_;
    for (const auto& s : exp_.steps) r.commands.push_back(s.command);
    r.reproduce = reproduce_command();
    // Only a binary that offers `info` is asked (the tests' fake binaries do not).
    if (req_.commands.count("info")) r.info_text = binary_info();
    for (std::size_t i = 0; i + 1 < req_.child_flags.size(); ++i)
      if (req_.child_flags[i] == "--threads") r.threads = req_.child_flags[i + 1];
    r.error = error;
    try {
      return write_report(r);
    } catch (const std::exception& e) {
      out_ << "ragruss run: could not write " << (dir_ / "report.md").string() << ": " << e.what() << "\n";
      return dir_ / "report.md";
    }
  }

  std::string where(const std::string& key_path) const { return exp_.file.string() + ": " + key_path; }

  void select() {
    RAGRUSS_CHECK(req_.from_step.empty() || req_.only_step.empty(), "give --from or --only, not both");
    const std::string& name = req_.only_step.empty() ? req_.from_step : req_.only_step;
    int first = 0;
    if (!name.empty()) {
      first = exp_.find(name);
      if (first < 0) {
        std::string list;
        for (const auto& s : exp_.steps) list += (list.empty() ? "" : ", ") + s.name;
        RAGRUSS_FAIL((req_.only_step.empty() ? "--from " : "--only ")
                     << name << ": " << exp_.file.string() << " has no step of that name (steps: " << list << ")");
      }
    }
    selected_.assign(exp_.steps.size(), false);
    for (std::size_t i = 0; i < exp_.steps.size(); ++i)
      selected_[i] = req_.only_step.empty() ? static_cast<int>(i) >= first : static_cast<int>(i) == first;
  }

  // Every folder problem is an error before anything runs.
  void check_folders() {
    for (std::size_t i = 0; i < exp_.steps.size(); ++i) {
      const Step& s = exp_.steps[i];
      if (s.is_path()) continue;
      const fs::path f = folder(s);
      const std::string key_path = "steps." + s.name;
      if (fs::exists(f) && !fs::is_directory(f))
        RAGRUSS_FAIL(where(key_path) << ": " << f.string() << " is a file, not a step folder; move it away");
      StoredStep st = read_stored(f, s.manifest);
      if (fs::exists(f) && !st.exists && !folder_empty(f))
        RAGRUSS_FAIL(
            where(key_path) << ": " << f.string()
                            << " holds files that `ragruss run` did not write (no run_step.json); move or delete it, "
                               "or use another --runs-dir or experiment name");
      if (st.exists && st.record.value("experiment_file", "") != file_id_)
        RAGRUSS_FAIL(where("name") << ": " << f.string() << " was written by another experiment file, "
                                   << st.record.value("experiment_file", "?") << ", of the same name \"" << exp_.name
                                   << "\"; give one of them another name (or use another --runs-dir)");
      stored_[s.name] = std::move(st);
    }
    // Inputs of the selected steps that are not selected must be finished already.
    for (std::size_t i = 0; i < exp_.steps.size(); ++i) {
      if (!selected_[i]) continue;
      for (const auto& in : exp_.steps[i].inputs) {
        const int j = exp_.find(in);
        const Step& dep = exp_.steps[j];
        if (selected_[j] || dep.is_path()) continue;
        RAGRUSS_CHECK(stored_[dep.name].finished, "step "
                                                      << exp_.steps[i].name << " needs step " << dep.name
                                                      << ", which is not selected (--from/--only) and not finished (no "
                                                      << manifest_file(dep).string() << "); run it first");
      }
    }
  }

  // The child's command line without the binary and the per-run flags (this is what the key hashes).
  std::vector<std::string> key_argv(const Step& s) const {
    auto resolve = [&](const std::string& text) {
      return resolve_references(
          text, [&](const std::string& ref) { return folder(exp_.steps[exp_.find(ref)]).string(); },
          [&](const std::string& ref, const std::string& field) { return manifest_field(ref, field); });
    };
    std::vector<std::string> argv{s.command};
    for (const auto& a : s.args) {
      if (a.switch_only) {
        argv.push_back("--" + a.flag);
        continue;
      }
      for (const auto& v : a.values) {
        argv.push_back("--" + a.flag);
        argv.push_back(resolve(v));
      }
    }
    if (!s.config.empty()) {
      argv.push_back("--config");
      argv.push_back(s.config);
    }
    for (const auto& st : s.sets) {
      argv.push_back("--set");
      argv.push_back(st.key + "=" + resolve(st.value));
    }
    argv.push_back("--out");
    argv.push_back((s.out.empty() ? folder(s) : folder(s) / s.out).string());
    return argv;
  }

  // Contents of the files the step's own (non-reference) values name.
  json named_files(const Step& s) const {
    json files = json::object();
    auto consider = [&](const std::string& value) {
      if (value.empty() || value == "." || value == ".." || value == "/" || !references_in(value).empty()) return;
      if (value.find('/') == std::string::npos && value.find('.') == std::string::npos) return;  // not a path
      fs::path p;
      std::error_code ec;
      if (fs::exists(value, ec)) {
        p = value;
      } else if (fs::path(value).is_relative()) {
        try {
          p = find_resource(value);
        } catch (const Error&) {
          return;
        }
      } else {
        return;
      }
      files[value] = content_hash(p);
    };
    if (!s.config.empty()) files[s.config] = content_hash(s.config_file);
    for (const auto& a : s.args)
      for (const auto& v : a.values) consider(v);
    for (const auto& st : s.sets) consider(st.value);
    return files;
  }

  std::string input_hash(const std::string& name) {
    const Step& s = exp_.steps[exp_.find(name)];
    if (s.is_path()) {
      auto it = path_hashes_.find(name);
      if (it == path_hashes_.end()) it = path_hashes_.emplace(name, content_hash(s.path)).first;
      return it->second;
    }
    return sha256_file(manifest_file(s));
  }

  // The key record of a step whose inputs are all finished.
  json key_record(const Step& s) {
    json r;
    r["command"] = s.command;
    r["argv"] = key_argv(s);
    r["files"] = named_files(s);
    json inputs = json::object();
    for (const auto& in : s.inputs) inputs[in] = input_hash(in);
    r["inputs"] = inputs;
    // The key sees the experiment's own folder as a placeholder, so a runs folder that moves (or is
    // named another way: --runs-dir /abs/runs) keeps its keys.
    std::vector<std::string> portable;
    const std::string d = dir_.string();
    for (std::string a : r["argv"].get<std::vector<std::string>>()) {
      for (std::size_t p = a.find(d); p != std::string::npos; p = a.find(d, p + 1)) {
        const std::size_t end = p + d.size();
        if ((p == 0 || a[p - 1] == '=') && (end == a.size() || a[end] == '/'))
          a.replace(p, d.size(), "${experiment_dir}");
      }
      portable.push_back(a);
    }
    r["key"] = sha256_hex(
        json{{"command", r["command"]}, {"argv", portable}, {"files", r["files"]}, {"inputs", r["inputs"]}}.dump());
    return r;
  }

  // Why a step with this key record runs, or "" when it is done.
  std::string why_run(const Step& s, const json& rec) const {
    const StoredStep& st = stored_.at(s.name);
    const fs::path f = folder(s);
    const std::string previous = (dir_ / (s.name + ".previous")).string();
    if (!st.exists) return "new";
    const std::string before = st.record.value("key", "");
    if (before == rec["key"]) {
      if (!st.finished) return "unfinished run of the same key: resumes in " + f.string();
      if (req_.force) return "--force (done before; folder moves to " + previous + ")";
      return "";
    }
    std::vector<std::string> why;
    const auto a = argv_difference(st.record.value("argv", std::vector<std::string>{}),
                                   rec["argv"].get<std::vector<std::string>>());
    if (!a.empty()) why.push_back(a);
    const auto fd = json_map_difference(st.record.value("files", json::object()), rec["files"], "file");
    if (!fd.empty()) why.push_back(fd);
    const auto id = json_map_difference(st.record.value("inputs", json::object()), rec["inputs"], "input");
    if (!id.empty()) why.push_back(id);
    std::string text;
    for (const auto& w : why) text += (text.empty() ? "" : "; ") + w;
    return "key changed (" + (text.empty() ? std::string("other arguments") : text) + "); folder moves to " + previous;
  }

  void plan() {
    std::set<std::string> running;
    for (std::size_t i = 0; i < exp_.steps.size(); ++i) {
      const Step& s = exp_.steps[i];
      StepOutcome o;
      o.name = s.name;
      o.folder = folder(s);
      if (s.is_path()) {
        o.action = StepAction::kPath;
        o.key = input_hash(s.name);
        o.reason = "existing path, content " + short_key(o.key);
      } else if (!selected_[i]) {
        o.action = StepAction::kNotSelected;
        o.reason = stored_[s.name].finished ? "used as it is" : "not finished";
      } else {
        std::string upstream;
        int n_upstream = 0;
        for (const auto& in : s.inputs)
          if (running.count(in)) {
            upstream += (upstream.empty() ? "" : ", ") + in;
            ++n_upstream;
          }
        if (!upstream.empty()) {
          o.action = StepAction::kRun;
          o.reason = (n_upstream == 1 ? "input " + upstream + " runs" : "inputs " + upstream + " run") + " first";
          if (stored_[s.name].exists)
            o.reason += " (this folder then moves to " + (dir_ / (s.name + ".previous")).string() + ")";
        } else {
          const json rec = key_record(s);
          o.key = rec["key"];
          o.reason = why_run(s, rec);
          o.action = o.reason.empty() ? StepAction::kSkip : StepAction::kRun;
          if (o.reason.empty()) o.reason = "done, same key " + short_key(o.key);
        }
        if (o.action == StepAction::kRun) running.insert(s.name);
      }
      outcomes_.push_back(o);
    }
  }

  void print_plan() const {
    std::size_t width = 4;
    for (const auto& s : exp_.steps) width = std::max(width, s.name.size());
    out_ << "ragruss run: " << exp_.name << " (" << exp_.file.string() << ", " << exp_.steps.size() << " steps) -> "
         << dir_.string() << (req_.dry_run ? "  [dry run]" : "") << "\n";
    for (const auto& o : outcomes_)
      out_ << "  " << std::left << std::setw(static_cast<int>(width)) << o.name << "  " << std::setw(13)
           << action_name(o.action) << o.reason << "\n";  // 13: "not selected" and a space
    out_.flush();
  }

  void execute() {
    for (std::size_t i = 0; i < exp_.steps.size(); ++i) {
      StepOutcome& o = outcomes_[i];
      if (o.action != StepAction::kRun) continue;
      const Step& s = exp_.steps[i];
      const fs::path f = folder(s);
      json rec = key_record(s);
      o.key = rec["key"];
      // Re-read: an input that ran changed this step's key since the plan.
      const StoredStep st = read_stored(f, s.manifest);
      if (st.exists && st.record.value("key", "") == o.key && st.finished && !req_.force) {
        o.action = StepAction::kSkip;
        o.reason = "done, same key " + short_key(o.key);
        out_ << "== " << s.name << ": skipped (" << o.reason << ")\n";
        continue;
      }
      if (st.exists && (st.record.value("key", "") != o.key || st.finished)) {
        const fs::path previous = dir_ / (s.name + ".previous");
        fs::remove_all(previous);
        fs::rename(f, previous);
        out_ << "== " << s.name << ": moved the previous folder to " << previous.string() << "\n";
      }
      fs::create_directories(f);
      rec["format"] = kRunStepFormat;
      rec["format_version"] = kRunStepVersion;
      rec["experiment"] = exp_.name;
      rec["experiment_file"] = file_id_;
      rec["step"] = s.name;
      rec["status"] = "running";
      rec["started"] = utc_timestamp(std::chrono::system_clock::now());
      write_file_atomic(f / kRunStepFile, rec.dump(2) + "\n");  // before the child writes anything
      std::vector<std::string> argv{req_.binary.string()};
      for (const auto& a : rec["argv"]) argv.push_back(a.get<std::string>());
      for (const auto& a : req_.child_flags) argv.push_back(a);
      std::string shown;
      for (std::size_t k = 1; k < argv.size(); ++k) shown += " " + argv[k];
      out_ << "== " << s.name << ": ragruss" << shown << "\n";
      out_.flush();
      const fs::path log = f / "run_step.log";
      const auto t0 = std::chrono::steady_clock::now();
      const ChildResult r = run_child(argv, "[" + s.name + "] ", out_, log, [&](int pid) {
        rec["pid"] = pid;
        write_file_atomic(f / kRunStepFile, rec.dump(2) + "\n");
      });
      o.seconds = seconds_since(t0);
      if (r.exit_code != 0) {
        rec.erase("pid");
        rec["status"] = r.signal ? "killed" : "failed";
        rec["exit_status"] = r.exit_code;
        write_file_atomic(f / kRunStepFile, rec.dump(2) + "\n");
        const std::string how = r.signal ? "was killed by signal " + std::to_string(r.signal)
                                         : "failed with exit status " + std::to_string(r.exit_code);
        std::ostringstream message;
        message << "step " << s.name << " (ragruss " << s.command << ") " << how << " after " << std::fixed
                << std::setprecision(1) << o.seconds << " s; its output is in " << log.string()
                << "; `ragruss run` again resumes at this step";
        // The step's class of error is the run's (exit codes 2 and 74 in the README); others are 1.
        throw Error(message.str(), r.exit_code == 2    ? ErrorKind::missing_file
                                   : r.exit_code == 74 ? ErrorKind::environment
                                                       : ErrorKind::bad_input);
      }
      RAGRUSS_CHECK(fs::is_regular_file(manifest_file(s)),
                    "step " << s.name << " (ragruss " << s.command << ") exited 0 but wrote no "
                            << manifest_file(s).string()
                            << " (does its `out:` name the file it writes? `manifest:` the one it writes last?)");
      rec.erase("pid");
      rec["status"] = "finished";
      rec["finished"] = utc_timestamp(std::chrono::system_clock::now());
      rec["seconds"] = o.seconds;
      rec["manifest_sha256"] = sha256_file(manifest_file(s));
      write_file_atomic(f / kRunStepFile, rec.dump(2) + "\n");
      out_ << "== " << s.name << ": done in " << std::fixed << std::setprecision(1) << o.seconds << " s\n";
      out_.flush();
    }
  }

  void write_summary(std::chrono::steady_clock::time_point t0) const {
    json steps = json::array();
    for (const auto& o : outcomes_)
      steps.push_back({{"step", o.name},
                       {"action", action_name(o.action)},
                       {"reason", o.reason},
                       {"key", o.key},
                       {"folder", o.folder.string()},
                       {"seconds", o.seconds}});
    json s{{"format", "ragruss.run_summary"},
           {"format_version", 1},
           {"experiment", exp_.name},
           {"experiment_file", file_id_},
           {"finished", utc_timestamp(std::chrono::system_clock::now())},
           {"seconds", seconds_since(t0)},
           {"steps", steps}};
    write_file_atomic(dir_ / "run_summary.json", s.dump(2) + "\n");
  }

  void print_timings(const ExperimentSummary& summary) const {
    out_ << "ragruss run: " << exp_.name << " finished in " << std::fixed << std::setprecision(1) << summary.seconds
         << " s (" << summary.ran << " ran, " << summary.skipped << " skipped); outputs under " << dir_.string()
         << "\n";
    for (const auto& o : outcomes_)
      if (o.action == StepAction::kRun)
        out_ << "  " << o.name << ": " << std::fixed << std::setprecision(1) << o.seconds << " s\n";
  }

  const ExperimentRequest& req_;
  std::ostream& out_;
  Experiment exp_;
  std::string file_id_;
  fs::path dir_;
  std::vector<bool> selected_;
  std::map<std::string, StoredStep> stored_;
  std::map<std::string, std::string> path_hashes_;
  std::vector<StepOutcome> outcomes_;
};

}  // namespace

const char* action_name(StepAction a) {
  switch (a) {
    case StepAction::kRun:
      return "run";
    case StepAction::kSkip:
      return "skip";
    case StepAction::kPath:
      return "path";
    case StepAction::kNotSelected:
      return "not selected";
  }
  return "?";
}

std::string content_hash(const fs::path& path) {
  if (fs::is_regular_file(path)) return sha256_file(path);
  RAGRUSS_CHECK_FOUND(fs::is_directory(path), path.string() << ": no such file or folder");
  return sha256_hex(hash_tree(path, path).dump());
}

ExperimentSummary run_experiment(const ExperimentRequest& request) { return Runner(request).run(); }

}  // namespace ragruss::experiment
