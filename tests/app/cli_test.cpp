// The ragruss executable as a user meets it: help, version, and one clear line for bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <regex>
#include <sstream>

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
  for (const char* expected : {"phantom", "slice", "demos", "dataset", "pretrain-encoder", "features", "encode",
                               "train-retriever", "eval-topk", "tokenize", "generate", "launch", "info"}) {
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
  const auto r = run_ragruss("phantom --config /nonexistent/x.yaml --out /nonexistent/out");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("/nonexistent/x.yaml"), std::string::npos) << r.output;
}

// A command whose inputs are all flags refuses --config and --set instead of ignoring their keys.
TEST(Cli, CommandsWithoutOptionsRefuseConfigAndSet) {
  test::TempDir dir;
  test::write_text(dir / "opts.yaml", "k: 5\n");
  test::write_text(dir / "f.h5", "");  // the flags' own checks pass: only --set is wrong
  std::filesystem::create_directories(dir / "r");
  std::filesystem::create_directories(dir / "d");
  const std::string d = "'" + dir.path().string() + "/";
  for (const std::string& args : {"info --config '" + (dir / "opts.yaml").string() + "'", std::string("info --set k=5"),
                                  "eval-topk --retriever " + d + "r' --dataset " + d + "d' --features " + d +
                                      "f.h5' --out " + d + "out' --set top_k=5"}) {
    const auto r = run_ragruss(args);
    EXPECT_EQ(r.exit_code, 1) << args << ": " << r.output;  // bad input
    EXPECT_NE(r.output.find("takes no options file"), std::string::npos) << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));
}

TEST(Cli, ThreadsFlagReachesTorch) {
  const auto r = run_ragruss("info --threads 2");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("torch intra-op threads: 2"), std::string::npos) << r.output;
}

// Config problems through a real subcommand: one line naming the file (or --set) and the key path.
class CliConfig : public ::testing::Test {
 protected:
  test::TempDir dir;
  test::CommandResult phantom(const std::string& extra) {
    return run_ragruss("phantom --subjects 1 --preset fast --out " + (dir / "out").string() + " " + extra);
  }
  static void expect_one_line(const test::CommandResult& r, const std::string& needle) {
    EXPECT_NE(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find(needle), std::string::npos) << "expected \"" << needle << "\" in:\n" << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  }
};

TEST_F(CliConfig, MalformedYaml) {
  test::write_text(dir / "bad.yaml", "anatomy: [1, 2\n");
  expect_one_line(phantom("--config " + (dir / "bad.yaml").string()), "bad.yaml: malformed YAML at line");
}

TEST_F(CliConfig, UnknownKeyNamesFileAndPath) {
  test::write_text(dir / "typo.yaml", "no_such_option: 3\n");
  expect_one_line(phantom("--config " + (dir / "typo.yaml").string()), "typo.yaml: no_such_option: unknown key");
}

TEST_F(CliConfig, WrongTypeFromSet) {
  expect_one_line(phantom("--set grid.spacing_mm=deep"),
                  "--set grid.spacing_mm=deep: grid.spacing_mm: expected a number, got \"deep\"");
  expect_one_line(phantom("--set grid.spacing_mm=-1"), "grid.spacing_mm: value -1 is out of range");
}

TEST_F(CliConfig, BadSetSyntax) { expect_one_line(phantom("--set novalue"), "expected key.path=value"); }

TEST_F(CliConfig, OutputFolderNotWritable) {
  test::write_text(dir / "file", "x");
  const auto r = run_ragruss("phantom --subjects 1 --preset fast --out " + (dir / "file").string() + "/sub");
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
}

TEST_F(CliConfig, UnreadableConfigFile) {
  const auto r = phantom("--config " + (dir / "missing.yaml").string());
  EXPECT_EQ(r.exit_code, 2) << r.output;  // missing file
  EXPECT_NE(r.output.find("missing.yaml"), std::string::npos) << r.output;
}

TEST_F(CliConfig, SetThatCreatesAnUnknownSectionNamesTheSet) {
  const auto r = phantom("--set probe.depth_mm=30");
  expect_one_line(r, "--set probe.depth_mm=30: probe: unknown key");
  EXPECT_EQ(r.output.find("<defaults>"), std::string::npos) << r.output;
  EXPECT_EQ(r.exit_code, 1) << r.output;
}

// Range errors of flags read as ranges a person can use (CLI11's own read "0 to 1.797693e+308").
TEST(Cli, RangeErrorsReadAsRanges) {
  test::TempDir dir;
  for (const auto& [args, needle] : std::vector<std::pair<std::string, std::string>>{
           {"phantom --subjects 0", "--subjects: 0 is out of range: expected an integer in [1, 100000]"},
           {"phantom --subjects many", "--subjects: expected an integer in [1, 100000], got \"many\""},
           {"phantom --subjects 1 --threads -1", "--threads: -1 is out of range: expected an integer in [0, 4096]"},
           {"launch --nproc 65 -- info", "--nproc: 65 is out of range: expected an integer in [1, 64]"}}) {
    const auto r = run_ragruss(args + " --out " + (dir / "out").string());
    EXPECT_EQ(r.exit_code, 1) << args << "\n" << r.output;
    EXPECT_NE(r.output.find(needle), std::string::npos) << args << "\n" << r.output;
    EXPECT_EQ(r.output.find("e+308"), std::string::npos) << r.output;
    EXPECT_EQ(r.output.find("1797693"), std::string::npos) << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  }
}

// Scripts must be able to tell: an unknown command is an error even when --help follows it.
TEST(Cli, UnknownSubcommandWithHelpIsAnError) {
  for (const char* args : {"no-such-step --help", "no-such-step", "--quiet-typo no-such-step -h"}) {
    const auto r = run_ragruss(args);
    EXPECT_EQ(r.exit_code, 1) << args << "\n" << r.output;
    EXPECT_NE(r.output.find("unknown command \"no-such-step\""), std::string::npos) << r.output;
    EXPECT_NE(r.output.find("phantom"), std::string::npos) << "lists the commands: " << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  }
  EXPECT_EQ(run_ragruss("phantom --help").exit_code, 0);
  EXPECT_EQ(run_ragruss("--help").exit_code, 0);
}

// One exit code per class of error, as the README documents: 1 bad input, 2 missing file.
TEST(Cli, ExitCodesPerClass) {
  test::TempDir dir;
  EXPECT_EQ(run_ragruss("frobnicate").exit_code, 1);
  EXPECT_EQ(run_ragruss("info --no-such-flag").exit_code, 1);
  EXPECT_EQ(run_ragruss("phantom --subjects 0 --out " + (dir / "o").string()).exit_code, 1);
  EXPECT_EQ(run_ragruss("phantom --subjects 1 --out " + (dir / "o").string() + " --set grid.spacing_mm=deep").exit_code,
            1);
  EXPECT_EQ(run_ragruss("phantom").exit_code, 1);  // --out is required
  EXPECT_EQ(run_ragruss("phantom --config /nonexistent/x.yaml --out /nonexistent/out").exit_code, 2);
  const auto r =
      run_ragruss("eval-topk --retriever /nonexistent/r --dataset /nonexistent/d --features /nonexistent/f.h5");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("/nonexistent/"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace ragruss
