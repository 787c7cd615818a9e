#pragma once
// Subcommand registry and the shared flags. A subcommand is one file, cmd_<name>.cpp:
//
//   namespace {
//   void setup(ragruss::app::Command& cmd) {
//     cmd.add_out("output folder");
//     cmd.app->add_option("--subjects", subjects, "...");
//     cmd.run = [&cmd] { ... call one library function ... };
//   }
//   const ragruss::app::Registration reg{"phantom", "generate synthetic volunteers", setup, 10};
//   }
//
// Every subcommand gets --config, --set, --threads, --log-level and --quiet.
//
// Exit codes, one per class of error (README, "Every subcommand accepts"):
//   0 success; 1 bad input (a flag, option, config value or data that is wrong, an unknown command);
//   2 missing file (an input file or folder that does not exist); 74 environment (the system refused:
//   a full disk, a read-only or unwritable folder, a permission denied, an output folder locked by
//   another ragruss process); 70 internal error (a bug). exit_code_for() maps ragruss::ErrorKind.
#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "ragruss/core/config.h"

namespace ragruss::app {

struct CommonOptions {
  std::string config_file;        // --config FILE
  std::vector<std::string> sets;  // --set a.b=value, applied in order after the file
  std::string out;                // --out (where the subcommand declares it)
  std::uint64_t seed = 0;         // --seed (where declared)
  int threads = 0;                // --threads; 0 = all cores
  std::string log_level = "info";
  bool quiet = false;
};

struct Command {
  CLI::App* app = nullptr;
  CommonOptions common;
  std::function<void()> run;
  // False for a command whose inputs are all flags (no options struct): then a --config or --set is
  // refused instead of being read and ignored.
  bool reads_options = true;

  // Shared flags, defined once here.
  CLI::Option* add_out(const std::string& help, bool required = true);
  CLI::Option* add_seed(std::uint64_t default_seed, const std::string& help = "random seed (same seed, same outputs)");
  // After add_seed: a --seed given on the command line replaces `seed` (the options file's); else it stays.
  void override_seed(std::uint64_t& seed) const;
  // --workflow FILE into `file`; `when_absent` says which workflow an empty value means.
  CLI::Option* add_workflow(std::string& file, const std::string& when_absent = "configs/workflow/carotid.yaml");
  // -k,--top-k K (>= 1): the retrieval report's Top@1 .. Top@K.
  CLI::Option* add_top_k(int& k);
  // A required input flag naming a folder (add_input_dir) or a file (add_input_file) that must exist.
  CLI::Option* add_input_dir(const std::string& flag, std::string& dir, const std::string& help);
  CLI::Option* add_input_file(const std::string& flag, std::string& file, const std::string& help);

  // defaults <- --config file <- --set overrides, as a Document (origins kept for errors).
  config::Document document() const;
  // Options struct T filled from document() (or from its `section` when non-empty).
  template <class T>
  T options(const std::string& section = "") const {
    config::Document doc = document();
    if (!section.empty()) doc = config::section(doc, section);
    T value;
    config::read(doc, value);
    return value;
  }
};

// The dataset recipe of `ragruss dataset --recipe` and `ragruss cross-validate --recipe` when none is given.
inline constexpr const char* kDefaultRecipe = "datasets/carotid.yaml";

// --extra-dataset DIR / --extra-features FILE, repeatable and paired in order: training splits of
// further datasets for the retriever (train-retriever, cross-validate).
struct ExtraTrainingArgs {
  std::vector<std::string> datasets, features;
  void add_to(CLI::App* app);
  // (dataset, features) pairs; throws Error when the two lists differ in length.
  std::vector<std::pair<std::string, std::string>> pairs() const;
};

// Integer range checks for numeric flags, with messages a person can use:
//   ragruss: error: --subjects: 0 is out of range: expected an integer >= 1
CLI::Validator at_least(long long min);
CLI::Validator between(long long min, long long max);

inline constexpr int kExitBadInput = 1;
inline constexpr int kExitMissingFile = 2;
inline constexpr int kExitInternal = 70;     // sysexits EX_SOFTWARE
inline constexpr int kExitEnvironment = 74;  // sysexits EX_IOERR

using SetupFn = void (*)(Command&);

struct Registration {
  // `order` sorts subcommands in --help (pipeline order).
  Registration(const char* name, const char* purpose, SetupFn setup, int order);
};

struct RegisteredCommand {
  std::string name, purpose;
  SetupFn setup;
  int order;
};
std::vector<RegisteredCommand>& registry();

// Runs the CLI; returns the process exit code.
int main_entry(int argc, char** argv);

// Set in runtime.cpp: torch, OpenMP and OpenCV thread counts; warns about reference BLAS.
int configure_threads(int requested);

}  // namespace ragruss::app
