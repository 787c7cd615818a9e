// End to end: experiments/mini.yaml through the real ragruss binary: every step of the chain runs and
// each artifact loads (each step reads its inputs through the library's readers: icl the retriever,
// finetune the projector folder, eval-answers the model, evaluate the verified bundle; the test reads
// the JSON results and report.md), a second run skips every step, --dry-run changes nothing on disk,
// a changed value whose run is killed resumes at the killed step and re-runs exactly the steps
// downstream of the change, and bad experiment files fail before anything runs.
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "mini_fixture.h"
#include "ragruss/core/fileio.h"
#include "ragruss/experiment/runner.h"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace ragruss;

namespace {

using test::kMiniSteps;
using test::Mini;
// Downstream of train_retriever in mini.yaml.
const std::vector<std::string> kRetrieverDownstream = {"train_retriever", "eval_topk", "icl",     "finetune",
                                                       "eval_answers",    "export",    "evaluate"};

std::string binary() { return test::ragruss_binary(); }

std::map<std::string, std::string> all(const std::string& action, const std::vector<std::string>& steps = kMiniSteps) {
  std::map<std::string, std::string> out;
  for (const auto& s : steps) out[s] = action;
  return out;
}

}  // namespace

TEST(ExperimentE2E, MiniRunsSkipsRerunsDownstreamAndResumes) {
  ASSERT_FALSE(binary().empty()) << "RAGRUSS_BINARY not set (run through ctest)";
  Mini m;
  const auto t0 = std::chrono::steady_clock::now();
  auto r = m.run("");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(m.actions(), all("run"));
  const fs::path d = m.runs / "mini";
  for (const auto& s : kMiniSteps) {
    if (s != "export") {
      EXPECT_TRUE(fs::exists(d / s / "manifest.json")) << s;
      EXPECT_TRUE(fs::exists(d / s / "config.yaml")) << s;
    }
    const json rs = json::parse(read_text_file(d / s / "run_step.json"));
    EXPECT_EQ(rs["status"], "finished") << s;
  }
  // The artifacts are what the steps' readers accept.
  const json topk = json::parse(read_text_file(d / "eval_topk" / "topk.json"));
  EXPECT_FALSE(topk.empty());
  EXPECT_NE(read_text_file(d / "eval_topk" / "topk.md").find("|"), std::string::npos);
  EXPECT_FALSE(json::parse(read_text_file(d / "cross_validate" / "summary.json")).empty());
  EXPECT_TRUE(fs::exists(d / "features" / "features.h5"));
  EXPECT_TRUE(fs::exists(d / "pretrain_encoder" / "model.safetensors"));
  EXPECT_TRUE(fs::exists(d / "train_retriever" / "retriever.safetensors"));
  // The VLM half.
  EXPECT_TRUE(fs::exists(d / "icl" / "c_train.jsonl"));
  EXPECT_NE(read_text_file(d / "icl" / "c_test.jsonl").find("\"contexts\""), std::string::npos);
  for (const char* f : {"config.json", "model.safetensors", "tokenizer.model"})
    EXPECT_TRUE(fs::exists(d / "pretrain_lm" / f)) << f;
  for (const char* f : {"vlm.yaml", "projector.safetensors"}) {
    EXPECT_TRUE(fs::exists(d / "pretrain_projector" / f)) << f;
    EXPECT_TRUE(fs::exists(d / "finetune" / f)) << f;
  }
  EXPECT_TRUE(fs::is_directory(d / "finetune" / "adapter"));
  const json answers = json::parse(read_text_file(d / "eval_answers" / "answers.json"));
  EXPECT_TRUE(answers.contains("k")) << answers.dump();
  const json bundle = json::parse(read_text_file(d / "export" / "bundle" / "bundle.json"));
  EXPECT_EQ(bundle.value("format", ""), "ragruss.bundle");
  const json loop = json::parse(read_text_file(d / "evaluate" / "closed_loop.json"));
  EXPECT_EQ(loop["mode_order"], json({"rag-only", "vlm-only", "rag@1", "rag@2"})) << loop.dump();
  // report.md: every step, the tables of the steps that write one, dataset counts, environment, commands.
  EXPECT_NE(r.output.find("report: runs/mini/report.md"), std::string::npos) << r.output;
  const std::string report = read_text_file(d / "report.md");
  for (const auto& s : kMiniSteps) EXPECT_NE(report.find("| " + s + " | "), std::string::npos) << s;
  for (const char* t :
       {"### eval_topk: topk.md", "### cross_validate: summary.md", "### eval_answers: answers.md",
        "### evaluate: closed_loop.md", "## Datasets", "| stage | A train | A test |",
        "- test subjects (1): ", "trajectory.png", "## Environment", "BLAS_INFO=", "- CPU: ", "ragruss run "})
    EXPECT_NE(report.find(t), std::string::npos) << t << "\n" << report;
  std::cout << "first run: " << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s\n";

  // Second run: every step skipped, nothing rewritten.
  const auto before = m.snapshot();
  r = m.run("");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(m.actions(), all("skip"));
  auto after = m.snapshot();
  auto expected = before;
  for (const char* rewritten :
       {"mini", "mini/run_summary.json", "mini/experiment.yaml", "mini/report.md"}) {  // the last run's record
    after.erase(rewritten);
    expected.erase(rewritten);
  }
  EXPECT_EQ(after, expected);

  // --dry-run of a change: the plan, and nothing on disk changes.
  const auto still = m.snapshot();
  r = m.run("--dry-run --set steps.train_retriever.set.epochs=2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("key changed (arguments now \"epochs=2\", before \"epochs=1\")"), std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("input train_retriever runs first"), std::string::npos) << r.output;
  EXPECT_EQ(m.snapshot(), still);

  // The change itself, killed while its first step runs: the run stops naming the step; the next run
  // resumes it and runs exactly the steps downstream of the change (one pass over the VLM steps
  // keeps the test within its budget).
  const std::string change = "--set steps.train_retriever.set.epochs=2";
  std::ostringstream out;
  experiment::ChildResult killed;
  std::thread runner([&] { killed = experiment::run_child({"/bin/sh", "-c", m.command(change)}, "", out, {}); });
  std::string victim;
  for (int i = 0; i < 3000 && victim.empty(); ++i) {
    for (const auto& s : {"train_retriever", "eval_topk"}) {
      const fs::path f = d / s / "run_step.json";
      if (!fs::exists(f)) continue;
      json rs;
      try {
        rs = json::parse(read_text_file(f));
      } catch (...) {
        continue;
      }
      if (rs.value("key", "") == "" || !rs.contains("pid") || rs.value("status", "") != "running") continue;
      if (::kill(rs["pid"].get<int>(), SIGKILL) == 0) victim = s;
      break;
    }
    if (victim.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  runner.join();
  ASSERT_FALSE(victim.empty()) << out.str();
  std::cout << "killed step " << victim << "\n";
  EXPECT_EQ(killed.exit_code, 1) << out.str();
  EXPECT_NE(out.str().find("step " + victim + " (ragruss "), std::string::npos) << out.str();
  EXPECT_NE(out.str().find("was killed by signal 9"), std::string::npos) << out.str();
  EXPECT_FALSE(fs::exists(d / victim / "manifest.json"));
  EXPECT_TRUE(fs::exists(d / "report.md"));  // the report of a stopped run, as far as it went
  r = m.run("--dry-run " + change);
  EXPECT_NE(r.output.find("unfinished run of the same key"), std::string::npos) << r.output;
  r = m.run(change);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto want = all("skip");
  for (const auto& s : kRetrieverDownstream) want[s] = "run";
  if (victim != "train_retriever") want["train_retriever"] = "skip";  // it finished before the kill
  EXPECT_EQ(m.actions(), want);
  EXPECT_TRUE(fs::exists(d / victim / "manifest.json"));
  EXPECT_TRUE(fs::exists(d / "evaluate" / "closed_loop.json"));
  // The killed folder resumed in place; .previous holds the finished epochs=1 run.
  const json prev = json::parse(read_text_file(d / "train_retriever.previous" / "run_step.json"));
  EXPECT_NE(prev["argv"].dump().find("epochs=1"), std::string::npos) << prev.dump();
  EXPECT_EQ(prev.value("status", ""), "finished");
}

TEST(ExperimentE2E, BadFilesFailBeforeAnythingRuns) {
  ASSERT_FALSE(binary().empty()) << "RAGRUSS_BINARY not set (run through ctest)";
  test::TempDir dir;
  const std::string head =
      "format: ragruss.experiment\nformat_version: 1\nname: bad\nsteps:\n"
      "  phantom:\n    command: phantom\n    args: {subjects: 1, preset: fast}\n";
  struct Case {
    std::string body, key, hint;
  };
  const std::vector<Case> cases = {
      {"  demos:\n    command: demos\n    args: {subjects: '${phantom}'}\n    colour: red\n", "steps.demos.colour",
       "unknown key"},
      {"  demos:\n    command: demoz\n", "steps.demos.command", "unknown ragruss command \"demoz\""},
      {"  demos:\n    command: demos\n    args: {subject: '${phantom}'}\n", "steps.demos.args.subject",
       "has no option --subject"},
      {"  demos:\n    command: demos\n    args: {subjects: '${phantoms}'}\n", "steps.demos.args.subjects",
       "no step named \"phantoms\""},
      {"  demos:\n    command: demos\n    args: {subjects: '${dataset}'}\n  dataset:\n    command: dataset\n"
       "    args: {demos: '${demos}'}\n",
       "steps.demos.args.subjects", "cycle: demos -> dataset -> demos"},
      {"  demos:\n    command: demos\n    config: configs/demos/nope.yaml\n", "steps.demos.config", "no such file"},
  };
  const fs::path file = dir / "bad.yaml";
  for (const auto& c : cases) {
    test::write_text(file, head + c.body);
    const auto r =
        test::run_shell("cd '" + dir.path().string() + "' && '" + binary() + "' run bad.yaml --runs-dir runs");
    // Exit codes (README): 2 for a missing file, 1 for any other bad input.
    EXPECT_EQ(r.exit_code, c.hint == "no such file" ? 2 : 1) << r.output;
    EXPECT_NE(r.output.find("bad.yaml: " + c.key + ": "), std::string::npos) << r.output;
    EXPECT_NE(r.output.find(c.hint), std::string::npos) << r.output;
    EXPECT_FALSE(fs::exists(dir / "runs")) << c.body;
  }
}

// Every shipped experiment file plans (--dry-run from the checkout, where their `path:` steps such as
// models/encoder_tiny resolve); the paper-scale ones stop naming the weights they need.
TEST(ExperimentE2E, ShippedExperimentsPlan) {
  ASSERT_FALSE(binary().empty()) << "RAGRUSS_BINARY not set (run through ctest)";
  test::TempDir dir;
  fs::create_directories(dir / "bundle_run" / "bundle");
  const auto plan = [&](const std::string& file, const std::string& extra) {
    return test::run_shell("cd '" + test::source_dir().string() + "' && '" + binary() + "' run experiments/" + file +
                           " -n --runs-dir '" + (dir / "runs").string() + "' " + extra);
  };
  for (const char* file : {"demo.yaml", "default.yaml", "mini.yaml", "encoder_tiny.yaml", "encoder_dilation.yaml"}) {
    const auto r = plan(file, "");
    EXPECT_EQ(r.exit_code, 0) << file << "\n" << r.output;
    EXPECT_NE(r.output.find("dry run: nothing was run or written"), std::string::npos) << file << "\n" << r.output;
  }
  // unseen.yaml evaluates the bundle of the run its steps.bundle.path names.
  auto r = plan("unseen.yaml", "--set steps.bundle.path='" + (dir / "bundle_run").string() + "'");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("evaluate"), std::string::npos) << r.output;
  for (const char* file : {"paper/topk.yaml", "paper/closed_loop.yaml"}) {
    r = plan(file, "");
    EXPECT_NE(r.exit_code, 0) << file << "\n" << r.output;
    EXPECT_NE(r.output.find("steps.encoder.path"), std::string::npos) << file << "\n" << r.output;
  }
  EXPECT_FALSE(fs::exists(dir / "runs"));
}
