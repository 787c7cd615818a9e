#include "ragruss/core/manifest.h"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <ctime>
#include <regex>
#include <vector>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/version.h"

namespace fs = std::filesystem;

namespace ragruss {

namespace {
ProcessInfo& mutable_info() {
  static ProcessInfo info;
  return info;
}

// Removes the temporaries that killed processes left under `dir`: AtomicOutput's
// ".<stem>.tmp<pid>_<n><ext>" (core/fileio.cpp) whose pid is no live process. The caller holds the
// folder's lock, so no other step writes here; a live pid is kept all the same (`ragruss run` writes
// its run_step.json into the step's folder while the step starts). Returns how many went.
std::size_t remove_stale_temporaries(const fs::path& dir) {
  static const std::regex temporary(R"(^\..*\.tmp([0-9]{1,9})_[0-9]+.*$)");
  std::vector<fs::path> stale;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, fs::directory_options::skip_permission_denied, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    const std::string name = it->path().filename().string();
    std::smatch m;
    if (!std::regex_match(name, m, temporary)) continue;
    const pid_t pid = static_cast<pid_t>(std::stol(m[1].str()));
    if (pid == ::getpid() || ::kill(pid, 0) == 0 || errno == EPERM) continue;
    stale.push_back(it->path());
    if (it->is_directory(ec)) it.disable_recursion_pending();
  }
  std::size_t removed = 0;
  for (const auto& p : stale) removed += fs::remove_all(p, ec) > 0;
  return removed;
}
}  // namespace

void set_process_info(ProcessInfo info) { mutable_info() = std::move(info); }
const ProcessInfo& process_info() { return mutable_info(); }

std::string utc_timestamp(std::chrono::system_clock::time_point t) {
  const auto tt = std::chrono::system_clock::to_time_t(t);
  std::tm tm{};
  gmtime_r(&tt, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

RunManifest::RunManifest(std::string step, fs::path out_dir, std::uint64_t seed)
    : step_(std::move(step)), out_dir_(std::move(out_dir)), seed_(seed), start_(std::chrono::system_clock::now()) {
  ensure_output_dir(out_dir_);
  // Before anything in the folder changes: a second process stops here, the first one's files intact.
  lock_ = std::make_unique<OutputLock>(OutputLock::folder_lock_file(out_dir_), "output folder " + out_dir_.string());
  std::error_code ec;
  fs::remove(out_dir_ / "manifest.json", ec);  // a rerun is unfinished until it completes
  // A killed run of this step cannot remove its temporaries; the rerun does, before writing its own.
  const std::size_t stale = remove_stale_temporaries(out_dir_);
  log::set_file(out_dir_ / "log.txt");  // this step's messages also go to its folder
  RAGRUSS_LOG(info, step_ << ": writing to " << out_dir_.string());
  if (stale > 0) RAGRUSS_LOG(info, step_ << ": removed " << stale << " temporaries of a killed run");
}

RunManifest::~RunManifest() { log::set_file({}); }

void RunManifest::write_config(const YAML::Node& resolved) { config::write_yaml(out_dir_ / "config.yaml", resolved); }

void RunManifest::add_input(const fs::path& path) { inputs_.push_back(path); }
void RunManifest::add_output(const fs::path& path) { outputs_.push_back(path); }

nlohmann::json hash_tree(const fs::path& path, const fs::path& relative_to) {
  nlohmann::json out = nlohmann::json::object();
  auto rel = [&](const fs::path& p) {
    std::error_code ec;
    fs::path r = fs::relative(p, relative_to, ec);
    return (ec || r.empty()) ? p.string() : r.string();
  };
  if (fs::is_directory(path)) {
    std::vector<fs::path> files;
    for (const auto& e : fs::recursive_directory_iterator(path))
      if (e.is_regular_file()) files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      const std::string name = f.filename().string();
      if (name == "manifest.json" || name == "log.txt" || name.rfind(".", 0) == 0) continue;
      out[rel(f)] = sha256_file(f);
    }
  } else if (fs::is_regular_file(path)) {
    out[rel(path)] = sha256_file(path);
  } else {
    throw Error(path.string() + ": cannot hash: no such file or folder", ErrorKind::missing_file);
  }
  return out;
}

nlohmann::json RunManifest::finish() {
  nlohmann::json m;
  m["format"] = kFormat;
  m["format_version"] = kFormatVersion;
  m["step"] = step_;
  m["tool"] = "ragruss";
  m["version"] = version_string();
  m["git"] = git_hash();
  m["command_line"] = process_info().command_line;
  m["threads"] = process_info().threads;
  m["seed"] = seed_;
  m["started"] = utc_timestamp(start_);
  m["finished"] = utc_timestamp(std::chrono::system_clock::now());
  nlohmann::json in = nlohmann::json::object(), out = nlohmann::json::object();
  for (const auto& p : inputs_) in.update(hash_tree(p, fs::current_path()));
  for (const auto& p : outputs_) out.update(hash_tree(p, out_dir_));
  m["inputs"] = in;
  m["outputs"] = out;
  m["info"] = info_;
  write_file_atomic(out_dir_ / "manifest.json", m.dump(2) + "\n");
  return m;
}

}  // namespace ragruss
