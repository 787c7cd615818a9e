// The ragruss executable as a user meets it: help, version, and one clear line for bad input.
#include <gtest/gtest.h>

#include <regex>

#include "support/test_support.h"

namespace ragruss {
namespace {

using test::run_ragruss;

std::vector<std::string> listed_subcommands() {
  const auto r = run_ragruss("--help");
  std::vector<std::string> names;
  const auto pos = r.output.find("Subcommands:");
  if (pos == std::string::npos) return names;
  std::istringstream in(r.output.substr(pos));
  std::string line;
  std::getline(in, line);
  const std::regex row("^  ([a-z][a-z0-9-]*) +\\S.*$");
  while (std::getline(in, line)) {
    std::smatch m;
    if (std::regex_match(line, m, row)) names.push_back(m[1]);
  }
  return names;
}

TEST(Cli, HelpListsEverySubcommandWithAPurpose) {
  const auto r = run_ragruss("--help");
  EXPECT_EQ(r.exit_code, 0);
  const auto names = listed_subcommands();
  for (const char* expected : {"info"}) {
    EXPECT_NE(std::find(names.begin(), names.end(), expected), names.end()) << expected << " missing in\n" << r.output;
  }
  // Each subcommand's --help teaches the shared flags.
  for (const auto& name : names) {
    const auto h = run_ragruss(name + " --help");
    EXPECT_EQ(h.exit_code, 0) << name;
    for (const char* flag : {"--config", "--set", "--threads"})
      EXPECT_NE(h.output.find(flag), std::string::npos) << name << " --help lacks " << flag;
  }
}

TEST(Cli, VersionShowsVersionAndGitHash) {
  const auto r = run_ragruss("--version");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_TRUE(std::regex_search(r.output, std::regex("^ragruss [0-9]+\\.[0-9]+\\.[0-9]+ \\(git [0-9a-z-]+\\)")))
      << r.output;
}

TEST(Cli, UnknownSubcommandIsOneClearLine) {
  const auto r = run_ragruss("frobnicate");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("frobnicate"), std::string::npos) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
}

TEST(Cli, UnknownOptionIsOneClearLine) {
  const auto r = run_ragruss("info --no-such-flag");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("--no-such-flag"), std::string::npos) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
}

TEST(Cli, MissingConfigFileIsAnError) {
  const auto r = run_ragruss("info --config /nonexistent/x.yaml");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("/nonexistent/x.yaml"), std::string::npos) << r.output;
}

TEST(Cli, ThreadsFlagReachesTorch) {
  const auto r = run_ragruss("info --threads 2");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("torch intra-op threads: 2"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace ragruss
