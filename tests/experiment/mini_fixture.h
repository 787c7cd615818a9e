#pragma once
// experiments/mini.yaml run through the real ragruss binary in a scratch folder: the fixture of the
// slow experiment tests (experiment_e2e_test, kill_anywhere_test).
#include <cstdlib>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "ragruss/core/fileio.h"
#include "support/test_support.h"

namespace ragruss::test {

// Every step of experiments/mini.yaml, in order.
inline const std::vector<std::string> kMiniSteps = {
    "phantom",      "demos",          "dataset", "pretrain_encoder", "features",           "train_retriever",
    "eval_topk",    "cross_validate", "icl",     "pretrain_lm",      "pretrain_projector", "finetune",
    "eval_answers", "export",         "evaluate"};

// The ragruss binary under test (ctest sets RAGRUSS_BINARY); "" outside ctest.
inline std::string ragruss_binary() {
  const char* b = std::getenv("RAGRUSS_BINARY");
  return b ? b : "";
}

struct Mini {
  TempDir dir;
  std::filesystem::path runs = dir / "runs";
  std::filesystem::path exp = source_dir() / "experiments" / "mini.yaml";

  // The `ragruss run` command line, run from the scratch folder (the experiment's relative paths
  // resolve as shipped files).
  std::string command(const std::string& extra) const {
    return "cd '" + dir.path().string() + "' && exec '" + ragruss_binary() + "' run '" + exp.string() +
           "' --runs-dir runs -q " + extra;
  }
  CommandResult run(const std::string& extra) const { return run_shell(command(extra)); }
  // <runs>/mini/run_summary.json of the last run.
  nlohmann::json summary() const { return nlohmann::json::parse(read_text_file(runs / "mini" / "run_summary.json")); }
  // step -> action of the last run.
  std::map<std::string, std::string> actions() const {
    const nlohmann::json s = summary();
    std::map<std::string, std::string> out;
    for (const auto& st : s["steps"]) out[st["step"]] = st["action"];
    return out;
  }
  // Every path under runs with its size and modification time.
  std::map<std::string, std::string> snapshot() const {
    std::map<std::string, std::string> out;
    for (const auto& e : std::filesystem::recursive_directory_iterator(runs)) {
      std::ostringstream os;
      os << (e.is_regular_file() ? e.file_size() : 0) << " "
         << std::filesystem::last_write_time(e.path()).time_since_epoch().count();
      out[std::filesystem::relative(e.path(), runs).string()] = os.str();
    }
    return out;
  }
};

}  // namespace ragruss::test
