#pragma once
// Experiment files: a named list of steps, each one ragruss subcommand (or an existing path), whose
// inputs are the outputs of earlier steps. `ragruss run` executes them (runner.h).
//
//   format: ragruss.experiment
//   format_version: 1
//   name: mini                      # outputs under <runs>/mini/<step>/
//   params: {seed: 0}               # scalars, used as ${params.seed}
//   steps:                          # run in this order; names: letters, digits, _
//     phantom:
//       command: phantom            # a ragruss subcommand
//       args: {subjects: 8, preset: fast, seed: "${params.seed}"}   # quoted: { } are YAML flow syntax
//     dataset:                      # instead of a command: an existing file or folder, hashed by content
//       path: /data/carotid_dataset
//     features:
//       command: features
//       config: configs/features/default.yaml    # --config
//       set: {encoder.batch_size: 16}             # --set key=value, in order (nested mappings flatten)
//       args: {dataset: "${dataset}", encoder: configs/models/tiny.yaml}
//       out: features.h5            # --out <runs>/<name>/features/features.h5 (default: the folder)
//     export:                       # a command whose last file is not <folder>/manifest.json
//       command: export
//       out: bundle                 # --out <runs>/<name>/export/bundle
//       manifest: bundle/bundle.json   # what marks the step finished (default: manifest.json)
//
// args: flag name (without "--"; `_` may stand for `-`) -> a scalar, a list (the flag repeated) or
// true/false (a flag without value: given / omitted). `${step}` is that step's output folder (or
// its path), `${step}/sub/file` a file in it, `${step:key.path}` a value of its manifest.json
// (`${dataset:info.subjects.test}`: the test subjects, a list joined by ","); a step may only refer
// to earlier steps.
#include <yaml-cpp/yaml.h>

#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

namespace ragruss::experiment {

inline constexpr const char* kFormat = "ragruss.experiment";
inline constexpr int kFormatVersion = 1;

// Subcommands a ragruss binary offers: name -> its long option names (without "--") -> whether the
// option takes a value. Used to reject an unknown command or flag before anything runs.
using CommandTable = std::map<std::string, std::map<std::string, bool>>;

// One command-line piece of a step, before references are resolved.
struct StepArg {
  std::string flag;                 // "dataset" (passed as --dataset)
  std::vector<std::string> values;  // one per repetition; empty with `switch_only`
  bool switch_only = false;         // a flag without value (YAML true)
  std::string key_path;             // "steps.features.args.dataset", for messages
};
struct StepSet {
  std::string key;       // "split.train_count"
  std::string value;     // YAML text of the value ("7", "[a, b]")
  std::string key_path;  // "steps.dataset.set.split.train_count"
};

struct Step {
  std::string name;
  std::string command;                // subcommand; empty for a path step
  std::filesystem::path path;         // path step: an existing file or folder
  std::string config;                 // --config file as written ("" = none)
  std::filesystem::path config_file;  // config resolved to an existing file
  std::vector<StepSet> sets;
  std::vector<StepArg> args;
  std::string out;                         // --out relative to the step folder ("" = the folder itself)
  std::string manifest = "manifest.json";  // the file the command writes last (its completion), in the folder
  std::vector<std::string> inputs;         // names of the earlier steps it refers to, in first-use order
  bool is_path() const { return command.empty(); }
};

struct Experiment {
  std::filesystem::path file;  // as given
  std::string name;
  std::string description;
  std::map<std::string, std::string> params;
  std::vector<Step> steps;
  YAML::Node resolved;  // the document after --set, as run (saved beside the outputs)

  // Index of the step named `name`, or -1.
  int find(const std::string& name) const;
};

// Reads and checks an experiment file. `sets` are "key.path=value" overrides of the file itself
// (steps.<step>.set.<key>=v, steps.<step>.args.<flag>=v, params.<name>=v, ...). Every problem (an
// unknown key, a wrong type, an unknown command or flag when `commands` is non-empty, a reference
// to a missing, later or the same step, a cycle, a missing config file or path) throws Error naming
// the file (or --set) and the key path. Parameter references are substituted; step references are
// kept as written (resolved by the runner, which knows the folders). A `path` given by --set
// (steps.phantom.path=/data/volumes) turns a command step into a path step.
Experiment load_experiment(const std::filesystem::path& file, const std::vector<std::string>& sets,
                           const CommandTable& commands);

// A step reference's parts: ${step} or ${step:key.path}.
struct Reference {
  std::string step;
  std::string field;  // "info.subjects.test" of ${dataset:info.subjects.test}
  bool has_field = false;
};
Reference split_reference(const std::string& inner);  // inner: the text between ${ and }

// Replaces each ${step} in `text` by folder_of(step) (so ${step}/sub/file becomes a path inside it)
// and each ${step:key.path} by field_of(step, key.path) (throws Error when field_of is empty).
std::string resolve_references(const std::string& text, const std::function<std::string(const std::string&)>& folder_of,
                               const std::function<std::string(const std::string&, const std::string&)>& field_of = {});

// Names of the steps the ${...} references in `text` refer to (params already substituted).
std::vector<std::string> references_in(const std::string& text);

}  // namespace ragruss::experiment
