// Experiment files (experiments/*.yaml): load_experiment with a command table like the binary's, and
// the "#set " lines of the input (YAML comments) as --set overrides of the file.
#include <sstream>
#include <string>
#include <vector>

#include "fuzz_support.h"
#include "ragruss/experiment/experiment.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const ragruss::experiment::CommandTable kNoCommands;
  static const ragruss::experiment::CommandTable commands = {
      {"phantom",
       {{"out", true}, {"subjects", true}, {"preset", true}, {"seed", true}, {"config", true}, {"set", true}}},
      {"demos", {{"out", true}, {"volumes", true}, {"seed", true}, {"config", true}, {"set", true}}},
      {"dataset", {{"out", true}, {"demos", true}, {"recipe", true}, {"retriever-only", false}, {"set", true}}},
      {"export", {{"out", true}, {"encoder", true}, {"features", true}}},
  };
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> sets;
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);)
    if (line.rfind("#set ", 0) == 0) sets.push_back(line.substr(5));
  const auto path = ragruss::fuzz::write_input(data, size, "experiment.yaml");
  // Without a command table (commands and flags unchecked, the rest of the file gets parsed) and
  // with one.
  for (const auto* table : {&kNoCommands, &commands}) {
    ragruss::fuzz::expect_clean([&] {
      const auto e = ragruss::experiment::load_experiment(path, sets, *table);
      for (const auto& step : e.steps)
        for (const auto& arg : step.args)
          for (const auto& v : arg.values) ragruss::experiment::references_in(v);
    });
  }
  return 0;
}
