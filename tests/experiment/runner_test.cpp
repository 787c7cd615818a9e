// The runner over a fake ragruss (a shell script): planning, caching, resuming, moving aside, --dry-run,
// manifest values, the report.
#include "ragruss/experiment/runner.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/experiment/report.h"
#include "support/test_support.h"

namespace fs = std::filesystem;
using namespace ragruss;
using namespace ragruss::experiment;

namespace {

// `fake make --out DIR [--value V] [--input P]... [--config F] [--set K=V]... [--fail-once]`: appends
// "<step folder name>" to $FAKE_CALLS, writes DIR/out.txt (its arguments) and DIR/manifest.json last.
// --fail-once fails (after writing partial.txt) when partial.txt is absent, as a killed run would.
const char* kFake = R"SH(#!/bin/sh
cmd=$1; shift
out=""; fail=0; all="$cmd $*"
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out=$2; shift ;;
    --fail-once) fail=1 ;;
  esac
  shift
done
case "$out" in *.txt) dir=$(dirname "$out") ;; *) dir=$out ;; esac
mkdir -p "$dir"
echo "$(basename "$dir")" >> "$FAKE_CALLS"
echo "fake: $all"
rm -f "$dir/manifest.json"
if [ $fail = 1 ] && [ ! -f "$dir/partial.txt" ]; then echo half > "$dir/partial.txt"; echo "fake: failing" >&2; exit 3; fi
echo "$all" > "$dir/out.txt"
case "$out" in *.txt) echo "$all" > "$out" ;; esac
echo "{\"t\": \"$(date +%s%N)\", \"args\": \"$all\"}" > "$dir/manifest.json"
)SH";

CommandTable commands() {
  return {{"make",
           {{"out", true}, {"config", true}, {"set", true}, {"value", true}, {"input", true}, {"fail-once", false}}}};
}

// Every file under `root` with its contents (a snapshot to compare).
std::map<std::string, std::string> snapshot(const fs::path& root) {
  std::map<std::string, std::string> out;
  if (!fs::exists(root)) return out;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    const std::string rel = fs::relative(e.path(), root).string();
    out[rel] = e.is_regular_file() ? read_text_file(e.path()) : std::string("<dir>");
  }
  return out;
}

struct RunnerTest : ::testing::Test {
  test::TempDir dir;
  fs::path fake, calls, exp_file, runs;
  std::ostringstream log;

  void SetUp() override {
    fake = dir / "fake.sh";
    test::write_text(fake, kFake);
    fs::permissions(fake, fs::perms::owner_all);
    calls = dir / "calls.txt";
    ::setenv("FAKE_CALLS", calls.c_str(), 1);
    runs = dir / "runs";
    test::write_text(dir / "cfg.yaml", "lr: 1\n");
    test::write_text(dir / "data" / "v1.txt", "volume 1\n");
    exp_file = dir / "exp.yaml";
    write_experiment("");
  }

  // a -> b -> c, c also reads the path step `data`; d stands alone. `extra` goes into step b.
  void write_experiment(const std::string& extra_b, const fs::path& file = {}) {
    test::write_text(
        file.empty() ? exp_file : file,
        "format: ragruss.experiment\nformat_version: 1\nname: t\n"
        "params: {v: 1}\n"
        "steps:\n"
        "  a:\n    command: make\n    args: {value: '${params.v}'}\n"
        "  data:\n    path: " +
            (dir / "data").string() +
            "\n"
            "  b:\n    command: make\n    config: " +
            (dir / "cfg.yaml").string() +
            "\n"
            "    args: {input: '${a}/out.txt'" +
            extra_b +
            "}\n    set: {epochs: 2}\n"
            "  c:\n    command: make\n    args: {input: ['${b}/out.txt', '${data}']}\n    out: result.txt\n"
            "  d:\n    command: make\n    args: {value: alone}\n");
  }

  ExperimentSummary run(std::vector<std::string> sets = {}, bool dry = false, bool force = false,
                        const std::string& from = "", const std::string& only = "") {
    std::ofstream(calls, std::ios::trunc).close();
    ExperimentRequest r;
    r.experiment_file = exp_file;
    r.sets = std::move(sets);
    r.dry_run = dry;
    r.force = force;
    r.from_step = from;
    r.only_step = only;
    r.runs_dir = runs;
    r.binary = fake;
    r.commands = commands();
    log.str("");
    r.out = &log;
    return run_experiment(r);
  }

  std::vector<std::string> called() const {
    std::vector<std::string> out;
    std::ifstream in(calls);
    for (std::string line; std::getline(in, line);) out.push_back(line);
    return out;
  }

  static std::map<std::string, std::string> actions(const ExperimentSummary& s) {
    std::map<std::string, std::string> out;
    for (const auto& o : s.steps) out[o.name] = action_name(o.action);
    return out;
  }
};

using V = std::vector<std::string>;
using M = std::map<std::string, std::string>;

}  // namespace

TEST_F(RunnerTest, RunsThenSkipsThenRerunsExactlyDownstream) {
  auto s = run();
  EXPECT_EQ(called(), (V{"a", "b", "c", "d"}));
  EXPECT_EQ(s.ran, 4);
  EXPECT_TRUE(fs::exists(runs / "t" / "c" / "result.txt"));
  EXPECT_NE(read_text_file(runs / "t" / "c" / "result.txt")
                .find("--input " + (runs / "t" / "b").string() + "/out.txt --input " + (dir / "data").string()),
            std::string::npos);
  EXPECT_NE(read_text_file(runs / "t" / "b" / "out.txt")
                .find("--config " + (dir / "cfg.yaml").string() + " --set epochs=2 --out"),
            std::string::npos);
  EXPECT_TRUE(fs::exists(runs / "t" / "b" / "run_step.json"));
  EXPECT_TRUE(fs::exists(runs / "t" / "b" / "run_step.log"));
  EXPECT_TRUE(fs::exists(runs / "t" / "experiment.yaml"));
  EXPECT_TRUE(fs::exists(runs / "t" / "run_summary.json"));
  EXPECT_NE(log.str().find("[a] fake: make"), std::string::npos) << log.str();

  s = run();
  EXPECT_EQ(called(), V{});
  EXPECT_EQ(actions(s), (M{{"a", "skip"}, {"data", "path"}, {"b", "skip"}, {"c", "skip"}, {"d", "skip"}}));

  // One value of b: b and c run, a and d do not; b's old folder is kept as b.previous.
  s = run({"steps.b.set.epochs=3"});
  EXPECT_EQ(called(), (V{"b", "c"}));
  EXPECT_NE(log.str().find("key changed (arguments now \"epochs=3\", before \"epochs=2\")"), std::string::npos)
      << log.str();
  EXPECT_NE(log.str().find("input b runs first"), std::string::npos) << log.str();
  EXPECT_TRUE(fs::exists(runs / "t" / "b.previous" / "manifest.json"));
  EXPECT_EQ(run({"steps.b.set.epochs=3"}).ran, 0);

  // A parameter used by a: a, b, c run.
  run({"steps.b.set.epochs=3", "params.v=2"});
  EXPECT_EQ(called(), (V{"a", "b", "c"}));
}

TEST_F(RunnerTest, FileContentsAndPathStepsArePartOfTheKey) {
  run();
  test::write_text(dir / "cfg.yaml", "lr: 2\n");  // b's config file
  run();
  EXPECT_EQ(called(), (V{"b", "c"}));
  EXPECT_NE(log.str().find("file " + (dir / "cfg.yaml").string() + " changed"), std::string::npos) << log.str();
  test::write_text(dir / "data" / "v2.txt", "volume 2\n");  // the path step's content
  run();
  EXPECT_EQ(called(), (V{"c"}));
  EXPECT_NE(log.str().find("input data changed"), std::string::npos) << log.str();
}

TEST_F(RunnerTest, DryRunPrintsThePlanAndChangesNothing) {
  auto s = run({}, true);
  EXPECT_EQ(called(), V{});
  EXPECT_FALSE(fs::exists(runs));
  EXPECT_EQ(s.ran, 4);  // would run
  EXPECT_NE(log.str().find("dry run"), std::string::npos);
  run();
  const auto before = snapshot(runs);
  s = run({"steps.b.set.epochs=5"}, true);
  EXPECT_EQ(called(), V{});
  EXPECT_EQ(snapshot(runs), before);
  const std::string plan = log.str();
  EXPECT_NE(plan.find("a     skip"), std::string::npos) << plan;
  EXPECT_NE(plan.find("b     run"), std::string::npos) << plan;
  EXPECT_NE(plan.find("c     run          input b runs first"), std::string::npos) << plan;
  EXPECT_NE(plan.find("d     skip"), std::string::npos) << plan;
}

TEST_F(RunnerTest, AFailedStepStopsTheRunAndResumesInPlace) {
  write_experiment(", fail_once: true");
  try {
    run();
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("step b (ragruss make) failed with exit status 3"), std::string::npos) << msg;
    EXPECT_NE(msg.find((runs / "t" / "b" / "run_step.log").string()), std::string::npos) << msg;
  }
  EXPECT_EQ(called(), (V{"a", "b"}));
  EXPECT_FALSE(fs::exists(runs / "t" / "b" / "manifest.json"));
  EXPECT_NE(read_text_file(runs / "t" / "b" / "run_step.json").find("\"status\": \"failed\""), std::string::npos);
  EXPECT_NE(read_text_file(runs / "t" / "b" / "run_step.log").find("fake: failing"), std::string::npos);
  // Same key, unfinished: b runs again in the same folder (its partial.txt is still there).
  run({}, true);
  EXPECT_NE(log.str().find("unfinished run of the same key"), std::string::npos) << log.str();
  auto s = run();
  EXPECT_EQ(called(), (V{"b", "c", "d"}));
  EXPECT_TRUE(fs::exists(runs / "t" / "b" / "partial.txt"));
  EXPECT_FALSE(fs::exists(runs / "t" / "b.previous"));
  EXPECT_EQ(actions(s)["a"], "skip");
}

TEST_F(RunnerTest, ForceFromAndOnly) {
  run();
  run({}, false, true);
  EXPECT_EQ(called(), (V{"a", "b", "c", "d"}));
  run({}, false, true, "c");
  EXPECT_EQ(called(), (V{"c", "d"}));
  auto s = run({"steps.b.set.epochs=9"}, false, false, "", "d");  // b's change is not selected
  EXPECT_EQ(called(), V{});
  EXPECT_EQ(actions(s)["b"], "not selected");
  run({"steps.b.set.epochs=9"}, false, false, "", "b");
  EXPECT_EQ(called(), (V{"b"}));
  EXPECT_THROW(run({}, false, false, "nosuch"), Error);
}

TEST_F(RunnerTest, ProblemsAreErrorsBeforeAnythingRuns) {
  // An unselected input that never finished.
  try {
    run({}, false, false, "", "c");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("needs step b, which is not selected"), std::string::npos) << e.what();
  }
  EXPECT_EQ(called(), V{});
  // A folder the runner did not write.
  test::write_text(runs / "t" / "d" / "something.txt", "x");
  try {
    run();
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(exp_file.string() + ": steps.d: "), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("did not write"), std::string::npos) << e.what();
  }
  EXPECT_EQ(called(), V{});
  fs::remove_all(runs / "t" / "d");
  run();
  // Another experiment file of the same name.
  const fs::path other = dir / "other.yaml";
  write_experiment("", other);
  exp_file = other;
  try {
    run();
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(other.string() + ": name: "), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("another experiment file"), std::string::npos) << e.what();
  }
  EXPECT_EQ(called(), V{});
  // A bad file: nothing runs, nothing is written.
  fs::remove_all(runs);
  test::write_text(
      exp_file,
      "format: ragruss.experiment\nformat_version: 1\nname: t\nsteps:\n  a: {command: make, args: {input: '${z}'}}\n");
  EXPECT_THROW(run(), Error);
  EXPECT_FALSE(fs::exists(runs));
}

TEST_F(RunnerTest, ChildHelpers) {
  std::ostringstream out;
  const fs::path log_file = dir / "child.log";
  int pid = 0;
  auto r = run_child({"/bin/sh", "-c", "echo one; printf 'two\\rthree\\n' >&2; exit 4"}, "> ", out, log_file,
                     [&](int p) { pid = p; });
  EXPECT_EQ(r.exit_code, 4);
  EXPECT_GT(pid, 0);
  EXPECT_NE(out.str().find("> one\n"), std::string::npos) << out.str();
  EXPECT_NE(out.str().find("> three\n"), std::string::npos) << out.str();
  EXPECT_NE(read_text_file(log_file).find("one\n"), std::string::npos);
  r = run_child({"/bin/sh", "-c", "kill -9 $$"}, "", out, {});
  EXPECT_EQ(r.signal, 9);
  EXPECT_THROW(run_child({(dir / "missing").string()}, "", out, {}), Error);
  EXPECT_EQ(content_hash(dir / "data"), content_hash(dir / "data"));
  const std::string h = content_hash(dir / "data");
  test::write_text(dir / "data" / "v1.txt", "volume one\n");
  EXPECT_NE(content_hash(dir / "data"), h);
}

TEST_F(RunnerTest, KeysDoNotDependOnHowTheRunsFolderIsNamed) {
  run();
  const fs::path moved = dir / "elsewhere";
  fs::rename(runs, moved);
  runs = moved;  // as --runs-dir elsewhere after `mv runs elsewhere`
  auto s = run();
  EXPECT_EQ(called(), V{});
  EXPECT_EQ(s.skipped, 4);
}

TEST_F(RunnerTest, OneRunPerExperimentFolderAtATime) {
  // A second runner while the first one's step is running: the fake of step a waits for a file.
  test::write_text(dir / "slow.sh", std::string("#!/bin/sh\nwhile [ ! -f '") + (dir / "go").string() +
                                        "' ]; do sleep 0.05; done\nexec '" + fake.string() + "' \"$@\"\n");
  fs::permissions(dir / "slow.sh", fs::perms::owner_all);
  ExperimentRequest r;
  r.experiment_file = exp_file;
  r.runs_dir = runs;
  r.binary = dir / "slow.sh";
  r.commands = commands();
  std::ostringstream first_log, second_log;
  r.out = &first_log;
  std::string first_error;
  std::thread first([&] {
    try {
      run_experiment(r);
    } catch (const Error& e) {
      first_error = e.what();
    }
  });
  for (int i = 0; i < 500 && !fs::exists(runs / "t" / "a" / "run_step.json"); ++i) ::usleep(10000);
  r.out = &second_log;
  try {
    run_experiment(r);
    ADD_FAILURE() << "the second run was not refused";
  } catch (const Error& e) {
    // The core OutputLock: the folder, the holder's PID (this process: the first runner is a thread).
    EXPECT_NE(std::string(e.what()).find("experiment folder " + (runs / "t").string() +
                                         ": in use by another ragruss process (PID " + std::to_string(::getpid())),
              std::string::npos)
        << e.what();
    EXPECT_EQ(e.kind(), ErrorKind::environment);
  }
  test::write_text(dir / "go", "");
  first.join();
  EXPECT_EQ(first_error, "");
  EXPECT_TRUE(fs::exists(runs / "t" / "d" / "manifest.json"));
}

TEST_F(RunnerTest, ManifestValuesAndAnotherCompletionFile) {
  // e passes a value of a's manifest.json; f writes its manifest one folder down and names it.
  test::write_text(exp_file,
                   "format: ragruss.experiment\nformat_version: 1\nname: t\nsteps:\n"
                   "  a:\n    command: make\n    args: {value: seven}\n"
                   "  e:\n    command: make\n    args: {value: '${a:args}'}\n"
                   "  f:\n    command: make\n    out: sub\n    manifest: sub/manifest.json\n"
                   "  g:\n    command: make\n    args: {input: '${f}/sub'}\n");
  run();
  EXPECT_EQ(called(), (V{"a", "e", "sub", "g"}));
  EXPECT_NE(read_text_file(runs / "t" / "e" / "out.txt").find("--value make --value seven --out"), std::string::npos)
      << read_text_file(runs / "t" / "e" / "out.txt");
  EXPECT_TRUE(fs::exists(runs / "t" / "f" / "sub" / "manifest.json"));
  EXPECT_EQ(run().ran, 0);  // f is done by its own manifest file
  // A key path the manifest lacks: the step stops naming it.
  test::write_text(exp_file,
                   "format: ragruss.experiment\nformat_version: 1\nname: t\nsteps:\n"
                   "  a:\n    command: make\n    args: {value: seven}\n"
                   "  e:\n    command: make\n    args: {value: '${a:info.nope}'}\n");
  try {
    run();
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("${a:info.nope}: "), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("has no info"), std::string::npos) << e.what();
  }
  // Bad syntax and a completion file outside the folder are errors of the file.
  test::write_text(exp_file,
                   "format: ragruss.experiment\nformat_version: 1\nname: t\nsteps:\n"
                   "  a:\n    command: make\n  e:\n    command: make\n    args: {value: '${a:x..y}'}\n");
  EXPECT_THROW(run(), Error);
  test::write_text(exp_file,
                   "format: ragruss.experiment\nformat_version: 1\nname: t\nsteps:\n"
                   "  a:\n    command: make\n    manifest: ../m.json\n");
  try {
    run();
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("steps.a.manifest: expected a file inside the step's folder"),
              std::string::npos)
        << e.what();
  }
}

TEST_F(RunnerTest, EveryRunWritesItsReport) {
  run({"steps.b.set.epochs=3"});
  const fs::path report = runs / "t" / "report.md";
  ASSERT_TRUE(fs::exists(report));
  EXPECT_NE(log.str().find("report: " + report.string()), std::string::npos) << log.str();
  const std::string text = read_text_file(report);
  EXPECT_NE(text.find("# Experiment t"), std::string::npos) << text;
  EXPECT_NE(text.find("| b | make | run | input a runs first |"), std::string::npos) << text;
  EXPECT_NE(text.find("| data | (path) | path |"), std::string::npos) << text;
  EXPECT_NE(text.find("ragruss run " + exp_file.string() + " --set steps.b.set.epochs=3 --runs-dir " + runs.string()),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("ragruss make --input " + (runs / "t" / "a").string() + "/out.txt"), std::string::npos) << text;
  run({"steps.b.set.epochs=3"});
  EXPECT_NE(read_text_file(report).find("| b | make | skip | done, same key"), std::string::npos);
}

TEST(Report, TablesDatasetCountsTimesAndFigures) {
  test::TempDir dir;
  const fs::path d = dir / "runs" / "x";
  test::write_text(d / "data" / "manifest.json",
                   R"({"info": {"subjects": {"train": ["vol_000", "vol_001"], "test": ["vol_002"]}, "frames": 30,
                       "windows": {"train": 20, "test": 6},
                       "stage_counts": {"a": {"train": {"Stage one": 12, "Stage two": 8}, "test": {"Stage one": 6}}}}})");
  test::write_text(d / "data" / "run_step.json",
                   R"({"status": "finished", "seconds": 2.5, "finished": "2026-12-18T05:00:00Z",
                       "argv": ["dataset", "--demos", "d d", "--out", "runs/x/data"]})");
  test::write_text(d / "demos" / "manifest.json", R"({"info": {"stage_counts": {"Stage one": 40, "Stage two": 2}}})");
  test::write_text(d / "topk" / "topk.md", "# Retrieval Top@k\n\n| stage | Top@1 |\n|---|---:|\n| one | 90.0 |\n");
  test::write_text(d / "topk" / "run_step.json", R"({"status": "running"})");
  test::write_text(d / "loop" / "rag@1" / "vol_002" / "trajectory.png", "png");
  test::write_text(d / "loop" / "closed_loop.md", "# Closed loop\n| mode |\n");
  ReportRequest r;
  r.experiment_name = "x";
  r.experiment_file = "experiments/x.yaml";
  r.dir = d;
  r.reproduce = "ragruss run experiments/x.yaml";
  r.info_text =
      "ragruss 0.1.0 (git abc)\ntorch intra-op threads: 2\n  - CPU capability usage: AVX2\n"
      "  - Build settings: BLAS_INFO=open, CXX_FLAGS=-O2, LAPACK_INFO=open, TORCH_VERSION=1.13.0, USE_CUDA=OFF\n";
  r.threads = "1";
  for (const char* s : {"demos", "data", "topk", "loop"}) {
    StepOutcome o;
    o.name = s;
    o.folder = d / s;
    o.action = StepAction::kSkip;
    o.reason = "done, same key";
    r.steps.push_back(o);
    r.commands.push_back(s);
  }
  const std::string text = render_report(r);
  EXPECT_NE(text.find("| data | data | skip | done, same key | 2.5 | 2026-12-18T05:00:00Z |"), std::string::npos)
      << text;
  EXPECT_NE(text.find("| topk | topk | skip | done, same key |  | running |"), std::string::npos) << text;
  EXPECT_NE(text.find("- train subjects (2): vol_000, vol_001"), std::string::npos) << text;
  EXPECT_NE(text.find("| stage | A train | A test |"), std::string::npos) << text;
  EXPECT_NE(text.find("### demos\n\n\n| stage | count |\n|---|---:|\n| Stage one | 40 |\n| Stage two | 2 |\n| "
                      "**total** | **42** |"),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("| Stage two | 8 | 0 |"), std::string::npos) << text;
  EXPECT_NE(text.find("| **total** | **20** | **6** |"), std::string::npos) << text;
  EXPECT_NE(text.find("### topk: topk.md"), std::string::npos) << text;
  EXPECT_NE(text.find("### Retrieval Top@k"), std::string::npos) << text;  // its heading, two levels down
  EXPECT_NE(text.find("| one | 90.0 |"), std::string::npos) << text;
  EXPECT_NE(text.find("### loop: closed_loop.md"), std::string::npos) << text;
  EXPECT_NE(text.find("[rag@1/vol_002/trajectory.png](loop/rag@1/vol_002/trajectory.png)"), std::string::npos) << text;
  EXPECT_NE(text.find("- ragruss 0.1.0 (git abc)"), std::string::npos) << text;
  EXPECT_NE(text.find("torch build: TORCH_VERSION=1.13.0, BLAS_INFO=open, LAPACK_INFO=open, USE_CUDA=OFF"),
            std::string::npos)
      << text;
  EXPECT_EQ(text.find("CXX_FLAGS"), std::string::npos) << text;
  EXPECT_NE(text.find("- threads per step: 1"), std::string::npos) << text;
  EXPECT_NE(text.find("ragruss dataset --demos 'd d' --out runs/x/data"), std::string::npos) << text;
  EXPECT_NE(text.find("ragruss run experiments/x.yaml"), std::string::npos) << text;
  EXPECT_EQ(write_report(r), d / "report.md");
  EXPECT_EQ(read_text_file(d / "report.md").substr(0, 14), "# Experiment x");
}
