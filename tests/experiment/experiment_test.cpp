// Experiment files: parsing, references, parameters and every kind of bad input.
#include "ragruss/experiment/experiment.h"

#include <gtest/gtest.h>

#include "ragruss/core/error.h"
#include "support/test_support.h"

namespace fs = std::filesystem;
using namespace ragruss;
using namespace ragruss::experiment;

namespace {

CommandTable commands() {
  return {{"make",
           {{"out", true},
            {"config", true},
            {"set", true},
            {"value", true},
            {"input", true},
            {"extra-input", true},
            {"switch", false}}},
          {"noout", {{"value", true}}}};
}

const char* kHeader = "format: ragruss.experiment\nformat_version: 1\nname: t\n";

struct Fixture : ::testing::Test {
  test::TempDir dir;
  fs::path write(const std::string& body, const std::string& name = "exp.yaml") {
    const fs::path p = dir / name;
    test::write_text(p, std::string(kHeader) + body);
    return p;
  }
  // The Error message of loading `body`, or "" when it loads.
  std::string error_of(const std::string& body, const std::vector<std::string>& sets = {}) {
    const fs::path p = write(body);
    return test::error_of([&] { load_experiment(p, sets, commands()); });
  }
};

}  // namespace

TEST_F(Fixture, ParsesStepsArgsSetsParamsAndReferences) {
  test::write_text(dir / "cfg.yaml", "a: 1\n");
  const fs::path p = write(
      "params: {seed: 7}\n"
      "steps:\n"
      "  first:\n"
      "    command: make\n"
      "    args: {value: '${params.seed}', switch: true}\n"
      "  data:\n"
      "    path: " +
      dir.path().string() +
      "\n"
      "  second:\n"
      "    command: make\n"
      "    config: " +
      (dir / "cfg.yaml").string() +
      "\n"
      "    set: {split: {train_count: 6}, epochs: 2, name: \"007\", list: [a, '${first}']}\n"
      "    args: {input: '${first}/out.txt', extra_input: ['${data}', '${first}'], switch: false}\n"
      "    out: result.txt\n");
  const Experiment e = load_experiment(p, {}, commands());
  EXPECT_EQ(e.name, "t");
  ASSERT_EQ(e.steps.size(), 3u);
  EXPECT_EQ(e.find("second"), 2);
  EXPECT_EQ(e.find("nope"), -1);
  const Step& first = e.steps[0];
  ASSERT_EQ(first.args.size(), 2u);
  EXPECT_EQ(first.args[0].flag, "value");
  EXPECT_EQ(first.args[0].values, std::vector<std::string>{"7"});
  EXPECT_TRUE(first.args[1].switch_only);
  EXPECT_TRUE(e.steps[1].is_path());
  const Step& second = e.steps[2];
  EXPECT_EQ(second.out, "result.txt");
  EXPECT_EQ(second.inputs, (std::vector<std::string>{"first", "data"}));
  ASSERT_EQ(second.args.size(), 2u);  // switch: false is omitted
  EXPECT_EQ(second.args[1].flag, "extra-input");
  EXPECT_EQ(second.args[1].values, (std::vector<std::string>{"${data}", "${first}"}));
  ASSERT_EQ(second.sets.size(), 4u);
  EXPECT_EQ(second.sets[0].key, "split.train_count");
  EXPECT_EQ(second.sets[0].value, "6");
  EXPECT_EQ(second.sets[2].value, "\"007\"");  // quoted stays a string for the child
  EXPECT_EQ(second.sets[3].value, "[a, \"${first}\"]");
  EXPECT_EQ(resolve_references("${first}/out.txt", [](const std::string& s) { return "runs/t/" + s; }),
            "runs/t/first/out.txt");
}

TEST_F(Fixture, SetOverridesTheFileByKeyPath) {
  const fs::path p = write(
      "params: {seed: 0}\nsteps:\n  a:\n    command: make\n    args: {value: '${params.seed}'}\n"
      "    set: {split.train_count: 6}\n");
  const Experiment e = load_experiment(
      p, {"params.seed=3", "steps.a.set.split.train_count=5", "steps.a.set.epochs=2", "name=other"}, commands());
  EXPECT_EQ(e.name, "other");
  EXPECT_EQ(e.steps[0].args[0].values[0], "3");
  ASSERT_EQ(e.steps[0].sets.size(), 2u);
  EXPECT_EQ(e.steps[0].sets[0].key, "split.train_count");
  EXPECT_EQ(e.steps[0].sets[0].value, "5");  // the nested --set replaces the flat key of the file
  EXPECT_EQ(e.steps[0].sets[1].key, "epochs");
  EXPECT_EQ(e.resolved["params"]["seed"].as<std::string>(), "3");
}

TEST_F(Fixture, BadFilesAreOneClearErrorNamingFileAndKey) {
  const std::string file = (dir / "exp.yaml").string();
  struct Case {
    std::string body, key, hint;
  };
  const std::vector<Case> cases = {
      {"steps:\n  a:\n    command: make\n    colour: red\n", "steps.a.colour", "unknown key"},
      {"steps:\n  a:\n    command: make\n  b:\n    comand: make\n", "steps.b.comand", "unknown key"},
      {"extra: 1\nsteps:\n  a: {command: make}\n", "extra", "unknown key"},
      {"steps:\n  a:\n    command: nosuch\n", "steps.a.command", "unknown ragruss command \"nosuch\""},
      {"steps:\n  a:\n    command: noout\n", "steps.a.command", "no --out"},
      {"steps:\n  a:\n    command: make\n    args: {colour: red}\n", "steps.a.args.colour", "has no option --colour"},
      {"steps:\n  a:\n    command: make\n    args: {out: x}\n", "steps.a.args.out", "the runner gives --out"},
      {"steps:\n  a:\n    command: make\n    args: {switch: 3}\n", "steps.a.args.switch", "takes no value"},
      {"steps:\n  a:\n    command: make\n    args: {input: '${ghost}'}\n", "steps.a.args.input",
       "no step named \"ghost\""},
      {"steps:\n  a:\n    command: make\n    args: {input: '${b}'}\n  b:\n    command: make\n", "steps.a.args.input",
       "comes later"},
      {"steps:\n  a:\n    command: make\n    args: {input: '${b}'}\n  b:\n    command: make\n    args: {input: "
       "'${a}'}\n",
       "steps.a.args.input", "cycle: a -> b -> a"},
      {"steps:\n  a:\n    command: make\n    set: {x: '${a}'}\n", "steps.a.set.x", "its own output"},
      {"steps:\n  a:\n    command: make\n    args: {value: '${params.nope}'}\n", "steps.a.args.value",
       "no parameter named"},
      {"steps:\n  a:\n    command: make\n    config: missing.yaml\n", "steps.a.config", "no such file: missing.yaml"},
      {"steps:\n  a:\n    path: /no/such/volumes\n", "steps.a.path", "no such file or folder"},
      {"steps:\n  a:\n    path: /tmp\n    command: make\n", "steps.a", "either command or path"},
      {"steps:\n  a:\n    path: /tmp\n    args: {value: 1}\n", "steps.a.args", "unknown key"},
      {"steps:\n  a:\n    command: make\n    out: ../x\n", "steps.a.out", "inside the step's folder"},
      {"steps:\n  bad-name:\n    command: make\n", "steps.bad-name", "letters, digits and _"},
      {"steps: {}\n", "steps", "no steps"},
  };
  for (const auto& c : cases) {
    const std::string msg = error_of(c.body);
    EXPECT_NE(msg.find(file + ": " + c.key + ":"), std::string::npos) << c.body << "\n-> " << msg;
    EXPECT_NE(msg.find(c.hint), std::string::npos) << c.body << "\n-> " << msg;
  }
}

TEST_F(Fixture, FormatAndVersionAreChecked) {
  const fs::path p = dir / "wrong.yaml";
  test::write_text(p, "format: ragruss.dataset_recipe\nformat_version: 1\nname: t\nsteps: {a: {command: make}}\n");
  try {
    load_experiment(p, {}, commands());
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(p.string() + ": format: "), std::string::npos) << e.what();
  }
  test::write_text(p, "format: ragruss.experiment\nformat_version: 2\nname: t\nsteps: {a: {command: make}}\n");
  try {
    load_experiment(p, {}, commands());
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("format_version: expected 1"), std::string::npos) << e.what();
  }
}

TEST_F(Fixture, ASetNamingAMissingStepNamesTheSet) {
  const std::string msg = error_of("steps:\n  a: {command: make}\n", {"steps.nosuch.set.epochs=3"});
  EXPECT_NE(msg.find("--set steps.nosuch.set.epochs=3: steps.nosuch: no step named \"nosuch\""), std::string::npos)
      << msg;
  const std::string typo = error_of("steps:\n  a: {command: make}\n", {"steps.a.sett.epochs=3"});
  EXPECT_NE(typo.find("--set steps.a.sett.epochs=3: steps.a.sett: unknown key"), std::string::npos) << typo;
}

TEST_F(Fixture, ASetPathReplacesACommandStepByData) {
  const fs::path p =
      write("steps:\n  a: {command: make, args: {value: 1}}\n  b: {command: make, args: {input: '${a}'}}\n");
  const Experiment e = load_experiment(p, {"steps.a.path=" + dir.path().string()}, commands());
  EXPECT_TRUE(e.steps[0].is_path());
  EXPECT_EQ(e.steps[0].path, dir.path());
  EXPECT_FALSE(e.steps[1].is_path());
  const std::string msg = error_of("steps:\n  a: {command: make}\n", {"steps.a.path=/no/such/dir"});
  EXPECT_NE(msg.find("--set steps.a.path=/no/such/dir: steps.a.path: no such file or folder"), std::string::npos)
      << msg;
}
