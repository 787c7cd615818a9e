// The `ragruss evaluate` step: outputs, determinism over threads, resume, errors, the CLI.
#include <gtest/gtest.h>

#include <atomic>
#include <fstream>

#include "fixture.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/eval/closed_loop.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss::eval {
namespace {

using ragruss::test::run_ragruss;
using ragruss::test::TempDir;

EvaluateRequest request(const fs::path& out, std::vector<std::string> modes, int threads) {
  EvaluateRequest r;
  r.subjects_dir = test::subjects_dir();
  r.out_dir = out;
  r.modes = std::move(modes);
  r.threads = threads;
  return r;
}

// Latencies are the one thing that differs between runs.
nlohmann::json without_latency(nlohmann::json j) {
  if (j.is_object()) {
    j.erase("latency_ms");
    j.erase("latencies_ms");
    for (auto& [k, v] : j.items()) v = without_latency(v);
  } else if (j.is_array()) {
    for (auto& v : j) v = without_latency(v);
  }
  return j;
}

std::vector<nlohmann::json> jsonl(const fs::path& file) {
  std::vector<nlohmann::json> out;
  std::ifstream in(file);
  std::string line;
  while (std::getline(in, line)) out.push_back(without_latency(nlohmann::json::parse(line)));
  return out;
}

TEST(Evaluate, WritesTheTableLogsAndFiguresAndIsTheSameOnAnyThreadCount) {
  TempDir dir;
  const auto one = run_evaluate(request(dir / "t1", {"oracle", "always-wrong"}, 1));
  const auto two = run_evaluate(request(dir / "t2", {"oracle", "always-wrong"}, 2));
  EXPECT_EQ(one.subjects, test::kSubjects);
  EXPECT_EQ(one.evaluated, 2 * test::kSubjects);
  for (const char* f : {"config.yaml", "manifest.json", "closed_loop.json", "closed_loop.md"})
    EXPECT_TRUE(fs::exists(dir / "t1" / f)) << f;
  const auto table = nlohmann::json::parse(read_text_file(dir / "t1" / "closed_loop.json"));
  EXPECT_EQ(without_latency(table),
            without_latency(nlohmann::json::parse(read_text_file(dir / "t2" / "closed_loop.json"))));
  EXPECT_EQ(without_latency(table), without_latency(one.table));
  EXPECT_DOUBLE_EQ(table["modes"]["oracle"]["average"].get<double>(), 1.0);
  for (const auto& [stage, x] : table["modes"]["oracle"]["per_stage"].items())
    EXPECT_DOUBLE_EQ(x.get<double>(), 1.0) << stage;
  EXPECT_DOUBLE_EQ(table["modes"]["always-wrong"]["average"].get<double>(), 1.0 / 6.0);
  EXPECT_EQ(table["modes"]["oracle"]["failures"], 0);
  EXPECT_EQ(table["modes"]["oracle"]["subjects"].size(), static_cast<std::size_t>(test::kSubjects));
  EXPECT_EQ(table["columns"].size(), 6u);
  for (const char* mode : {"oracle", "always-wrong"})
    for (const char* id : {"vol_000", "vol_001"}) {
      const fs::path d = dir / "t1" / mode / id;
      EXPECT_TRUE(fs::exists(d / "trajectory.png")) << d;
      EXPECT_TRUE(fs::exists(d / "result.json")) << d;
      const auto steps = jsonl(d / "steps.jsonl");
      ASSERT_FALSE(steps.empty());
      EXPECT_EQ(steps, jsonl(dir / "t2" / mode / id / "steps.jsonl")) << d;
      EXPECT_EQ(steps.size(), table["modes"][mode]["subjects"][id]["steps"].get<std::size_t>());
      EXPECT_TRUE(steps.front().contains("truth_stage"));
      EXPECT_TRUE(steps.front().contains("position_mm"));
      EXPECT_EQ(steps.back()["api"], "stop");
    }
  const std::string md = read_text_file(dir / "t1" / "closed_loop.md");
  EXPECT_NE(md.find("| oracle | 100.0 | 100.0 | 100.0 | 100.0 | 100.0 | 100.0 | 100.0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| always-wrong | 0.0 | 0.0 | 0.0 | 0.0 | 0.0 | 100.0 | 16.7 |"), std::string::npos) << md;
  EXPECT_NE(md.find("RAG-RUSS@2 (paper) | 97.8 | 95.0 | 81.7 | 100.0 | 25.0 | 75.0 | 79.1 |"), std::string::npos) << md;
  // The oracle enters every stage when it is annotated: offset 0 for CCA distal and bifurcation.
  EXPECT_NE(md.find("Stage entries (first predicted minus first annotated step"), std::string::npos) << md;
  EXPECT_NE(md.find("| oracle | 0 / 0 | 0 / 0 |"), std::string::npos) << md;
}

TEST(Evaluate, ResumesFinishedSubjectsAndRecomputesOthers) {
  TempDir dir;
  std::atomic<int> calls{0};
  auto counted = [&](const fs::path& out, int max_steps, const std::string& weights = "") {
    EvaluateRequest r = request(out, {"oracle"}, 2);
    r.options.loop.max_steps = max_steps;
    r.policy_fingerprint = weights;
    const PolicyFactory builtin = builtin_policy_factory();
    r.factory = [&, builtin](const std::string& mode, const PolicyContext& ctx) {
      ++calls;
      return builtin(mode, ctx);
    };
    r.known_modes = {"oracle"};
    return run_evaluate(r);
  };
  const auto first = counted(dir / "o", 400);
  EXPECT_EQ(calls.load(), test::kSubjects);
  EXPECT_EQ(first.evaluated, test::kSubjects);
  calls = 0;
  const auto again = counted(dir / "o", 400);
  EXPECT_EQ(calls.load(), 0);
  EXPECT_EQ(again.resumed, test::kSubjects);
  EXPECT_EQ(without_latency(again.table), without_latency(first.table));
  // A killed run: one subject's result missing (a partial log left behind).
  fs::remove(dir / "o" / "oracle" / "vol_001" / "result.json");
  ragruss::test::write_text(dir / "o" / "oracle" / "vol_001" / "steps.jsonl", "{\"step\": 0}\n");
  calls = 0;
  const auto resumed = counted(dir / "o", 400);
  EXPECT_EQ(calls.load(), 1);
  EXPECT_EQ(resumed.evaluated, 1);
  EXPECT_EQ(resumed.resumed, 1);
  EXPECT_EQ(without_latency(resumed.table), without_latency(first.table));
  // A result.json that is not one (not written by this step) is not trusted.
  ragruss::test::write_text(dir / "o" / "oracle" / "vol_000" / "result.json", "{\"per_stage\": ");
  calls = 0;
  EXPECT_EQ(counted(dir / "o", 400).evaluated, 1);
  EXPECT_EQ(calls.load(), 1);
  // Other policy weights: nothing is reused.
  calls = 0;
  EXPECT_EQ(counted(dir / "o", 400, "bundle sha 1").evaluated, test::kSubjects);
  // Other options: nothing is reused.
  calls = 0;
  const auto other = counted(dir / "o", 20);
  EXPECT_EQ(calls.load(), test::kSubjects);
  EXPECT_EQ(other.table["modes"]["oracle"]["failures"], test::kSubjects);  // 20 steps end before the stop
}

TEST(Evaluate, TheWindowIsThePoliciesUnlessTheOptionsNameOne) {
  TempDir dir;
  // Which previous frame the policy gets: D = window_frames - 1 steps back, in steps of the loop.
  auto run = [&](const std::string& name, int option, int policy_window) {
    EvaluateRequest r = request(dir / name, {"probe"}, 1);
    r.subject_ids = {"vol_000"};
    r.options.loop.max_steps = 12;
    r.options.loop.window_frames = option;
    r.policy_window_frames = policy_window;
    std::shared_ptr<std::vector<int>> same = std::make_shared<std::vector<int>>();
    const PolicyFactory builtin = builtin_policy_factory();
    r.factory = [builtin, same](const std::string&, const PolicyContext& ctx) -> Policy {
      auto oracle = std::make_shared<Policy>(builtin("oracle", ctx));
      auto frames = std::make_shared<std::vector<std::vector<std::uint8_t>>>();
      return [oracle, frames, same](const Observation& o) {
        const std::size_t n = static_cast<std::size_t>(o.rows) * o.cols;
        frames->emplace_back(o.current, o.current + n);
        // The first earlier step whose frame is the previous one: t - D.
        const std::vector<std::uint8_t> previous(o.previous, o.previous + n);
        int back = -1;
        for (int t = static_cast<int>(frames->size()) - 1; t >= 0; --t)
          if ((*frames)[static_cast<std::size_t>(t)] == previous) back = static_cast<int>(frames->size()) - 1 - t;
        same->push_back(back);
        return (*oracle)(o);
      };
    };
    r.known_modes = {"probe"};
    run_evaluate(r);
    return std::make_pair(same->back(), read_text_file(dir / name / "config.yaml"));
  };
  const auto [own, own_config] = run("own", 0, 0);  // built-in policies: 5 frames, D = 4
  EXPECT_EQ(own, 4);
  EXPECT_NE(own_config.find("window_frames: 5"), std::string::npos) << own_config;
  const auto [bundle, bundle_config] = run("bundle", 0, 8);  // a bundle trained on 8-frame windows
  EXPECT_EQ(bundle, 7);
  EXPECT_NE(bundle_config.find("window_frames: 8"), std::string::npos) << bundle_config;
  const auto [given, given_config] = run("given", 3, 8);  // the options name one: used as given
  EXPECT_EQ(given, 2);
  EXPECT_NE(given_config.find("window_frames: 3"), std::string::npos) << given_config;
  EXPECT_NE(ragruss::test::error_of([&] { run("one", 1, 0); }).find("loop.window_frames"), std::string::npos);
}

TEST(Evaluate, SubsetOfSubjects) {
  TempDir dir;
  EvaluateRequest r = request(dir / "o", {"oracle"}, 1);
  r.subject_ids = {"vol_001"};
  const auto s = run_evaluate(r);
  EXPECT_EQ(s.subjects, 1);
  EXPECT_EQ(s.table["subjects"], nlohmann::json::array({"vol_001"}));
  EXPECT_FALSE(fs::exists(dir / "o" / "oracle" / "vol_000"));
}

void expect_error(const EvaluateRequest& r, const std::string& needle) {
  try {
    run_evaluate(r);
    ADD_FAILURE() << "no error; expected one naming " << needle;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(Evaluate, BadInputsAreClearErrors) {
  TempDir dir;
  expect_error(request(dir / "a", {"oracle", "rag@2"}, 1), "unknown mode \"rag@2\" (known: oracle, always-wrong)");
  expect_error(request(dir / "a", {}, 1), "no modes");
  expect_error(request(dir / "a", {"oracle", "oracle"}, 1), "given twice");
  EvaluateRequest missing = request(dir / "a", {"oracle"}, 1);
  missing.subject_ids = {"vol_007"};
  expect_error(missing, "no subject folder \"vol_007\"");
  EvaluateRequest nowhere = request(dir / "a", {"oracle"}, 1);
  nowhere.subjects_dir = dir / "nothing";
  expect_error(nowhere, "subjects folder not found");
  // A subject folder without its volumes.
  fs::create_directories(dir / "broken" / "vol_000");
  fs::copy_file(test::subjects_dir() / "vol_000" / "annotation.yaml", dir / "broken" / "vol_000" / "annotation.yaml");
  EvaluateRequest broken = request(dir / "b", {"oracle"}, 1);
  broken.subjects_dir = dir / "broken";
  expect_error(broken, "volume.mha");
  EXPECT_FALSE(fs::exists(dir / "b" / "manifest.json"));
}

int lines_of(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

TEST(EvaluateCli, RunsAndReportsErrorsOnOneLine) {
  TempDir dir;
  const std::string subjects = " --subjects '" + test::subjects_dir().string() + "'";
  auto r = run_ragruss("evaluate" + subjects + " --out '" + (dir / "o").string() +
                       "' --modes oracle,always-wrong --subject-ids vol_000 --config configs/eval/closed_loop.yaml "
                       "--set loop.max_steps=300 -q");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("oracle: average 100.0 % over 1 subjects (0 failed"), std::string::npos) << r.output;
  EXPECT_TRUE(fs::exists(dir / "o" / "manifest.json"));
  EXPECT_NE(read_text_file(dir / "o" / "config.yaml").find("max_steps: 300"), std::string::npos);
  for (const auto& [args, needle] : std::vector<std::pair<std::string, std::string>>{
           {" --modes vlm-only", "unknown mode \"vlm-only\""},
           {" --modes oracle --subject-ids vol_009", "vol_009"},
           {" --modes oracle --set loop.window_frames=1", "loop.window_frames"},
           {" --modes oracle --set loop.speed=2", "loop.speed"}}) {
    r = run_ragruss("evaluate" + subjects + " --out '" + (dir / "e").string() + "'" + args + " -q");
    EXPECT_NE(r.exit_code, 0) << args << ": " << r.output;
    EXPECT_EQ(lines_of(r.output), 1) << args << ": " << r.output;
    EXPECT_NE(r.output.find(needle), std::string::npos) << args << ": " << r.output;
  }
}

}  // namespace
}  // namespace ragruss::eval
