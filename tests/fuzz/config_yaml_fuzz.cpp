// YAML options through the strict core loader: the input is a --config file; its lines that start
// with "#set " (YAML comments) are also applied as --set overrides. Read as a phantom overlay (the
// largest options tree), a probe file and a vision-tower YAML.
#include <sstream>
#include <string>
#include <vector>

#include "fuzz_support.h"
#include "ragruss/core/config.h"
#include "ragruss/phantom/options.h"
#include "ragruss/sim/probe.h"
#include "ragruss/vision/vision_config.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> sets;
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);)
    if (line.rfind("#set ", 0) == 0) sets.push_back(line.substr(5));
  const auto path = ragruss::fuzz::write_input(data, size, "options.yaml");
  ragruss::fuzz::expect_clean([&] { ragruss::phantom::load_options("fast", path.string(), sets); });
  ragruss::fuzz::expect_clean([&] { ragruss::sim::load_probe_options(path.string(), sets); });
  ragruss::fuzz::expect_clean([&] { ragruss::vision::load_vision_config_yaml(path); });
  return 0;
}
