#pragma once
// Run manifests: every step writes <out>/config.yaml (resolved options) and, when it completes,
// <out>/manifest.json: tool version, git hash, command line, seed, threads, start/end time (UTC),
// SHA-256 of inputs and outputs, and step-specific facts. A folder without manifest.json is an
// unfinished run.
#include <yaml-cpp/yaml.h>

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace ragruss {

class OutputLock;  // ragruss/core/fileio.h

// Process-wide facts set once by main.
struct ProcessInfo {
  std::vector<std::string> command_line;
  int threads = 1;
};
void set_process_info(ProcessInfo info);
const ProcessInfo& process_info();

class RunManifest {
 public:
  static constexpr const char* kFormat = "ragruss.manifest";
  static constexpr int kFormatVersion = 1;

  // `step` names the operation ("phantom", "dataset", ...). Creates out_dir (checking it is writable)
  // and holds its OutputLock until destroyed, so a second ragruss process writing the same folder
  // stops at once (Error naming the folder and the holder's PID) before it changes anything there.
  // Also sends log messages to <out>/log.txt until destroyed.
  RunManifest(std::string step, std::filesystem::path out_dir, std::uint64_t seed);
  ~RunManifest();
  RunManifest(const RunManifest&) = delete;
  RunManifest& operator=(const RunManifest&) = delete;

  // Writes <out>/config.yaml now, so a failed run still shows what it was asked to do.
  void write_config(const YAML::Node& resolved);
  void add_input(const std::filesystem::path& path);   // file or folder (every file inside is hashed)
  void add_output(const std::filesystem::path& path);  // file or folder, hashed at finish()
  nlohmann::json& info() { return info_; }             // step-specific facts (counts, metrics)

  // Hashes outputs and writes manifest.json atomically. Returns the manifest JSON.
  nlohmann::json finish();

  const std::filesystem::path& out_dir() const { return out_dir_; }

 private:
  std::string step_;
  std::filesystem::path out_dir_;
  std::unique_ptr<OutputLock> lock_;
  std::uint64_t seed_;
  std::chrono::system_clock::time_point start_;
  std::vector<std::filesystem::path> inputs_, outputs_;
  nlohmann::json info_ = nlohmann::json::object();
};

// Hashes every regular file under `path` (or the file itself): {relative path: sha256}.
nlohmann::json hash_tree(const std::filesystem::path& path, const std::filesystem::path& relative_to);

std::string utc_timestamp(std::chrono::system_clock::time_point t);

}  // namespace ragruss
