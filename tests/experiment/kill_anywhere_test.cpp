// Kill anywhere: experiments/mini.yaml runs once uninterrupted (the reference), is moved aside, and
// runs again in the same folder while each long step's process, and `ragruss run` itself, is killed
// with SIGKILL at seeded random moments, `ragruss run` being started again after every kill until the
// experiment finishes. It checks that
//  - after every kill nothing looks finished before it is: a step folder holding its manifest holds
//    exactly the reference's files; one without holds no final-named file that differs from the
//    reference's (allowed: temporaries ".name.tmp<pid>_<n>", export's "<out>.partial/" and
//    "<out>.lock", features' shards in "<out>.parts/", checkpoint/, logs, and *.jsonl files whose
//    complete lines are the reference's first lines);
//  - the finished run's files equal the reference's byte for byte (weights bit for bit), except the
//    values that record when or how fast something ran, or how the process got there (cache hits,
//    resumes: see kVolatileKeys and normalized()) and the
//    optimizer archives (see kOptimizerArchive), and no temporary is left behind.
// Not compared: the runner's own records (run_step.json: pid, times; run_step.log and every log.txt:
// timed log lines; <experiment>/report.md and run_summary.json: timings of the last run).
//
// Kill moments: the delay after the step's process appears, drawn uniformly from [0, the step's
// reference duration) by a seeded std::mt19937_64. A kill that lands after the step finished is
// counted as "late" (the run simply goes on); a kill point whose step had already finished (an
// earlier kill landed late, or a resumed step ended sooner) is counted as "not reached". The table
// printed at the end gives per step: tried, killed mid-step, late, not reached.
//
// Environment (the defaults are the `make test` size; RAGRUSS_KILL_POINTS=3 RAGRUSS_KILL_RUN_POINTS=10
// RAGRUSS_KILL_STEPS=all is the long variant):
//   RAGRUSS_KILL_SEED        seed of the kill moments (default 23)
//   RAGRUSS_KILL_POINTS      SIGKILLs of each step's own process (default 1)
//   RAGRUSS_KILL_RUN_POINTS  SIGKILLs of `ragruss run` while a step runs, each during another
//                            seeded step (default 2)
//   RAGRUSS_KILL_STEPS=all   every step of mini.yaml, not only the long ones
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "mini_fixture.h"
#include "ragruss/core/fileio.h"
#include "ragruss/experiment/runner.h"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace ragruss;
using Clock = std::chrono::steady_clock;

namespace {

// The long steps of the issue (mini.yaml's names), killed in the order mini.yaml runs them.
const std::set<std::string> kLongSteps = {"phantom",  "demos",           "dataset",     "pretrain_encoder",
                                          "features", "train_retriever", "pretrain_lm", "pretrain_projector",
                                          "finetune", "evaluate"};

// The file a step writes last (mini.yaml's `manifest:`; manifest.json unless given).
fs::path manifest_of(const std::string& step) { return step == "export" ? "bundle/bundle.json" : "manifest.json"; }

// JSON keys whose values record when or how fast something ran, at any depth; a file name limits a
// key to that file. Keys ending in "_ms" (latency_ms, latencies_ms, timing_ms, decode_ms, ...) too.
struct VolatileKey {
  const char* key;
  const char* only_in;  // nullptr: every file
};
const VolatileKey kVolatileKeys[] = {
    {"started", nullptr},              // manifest.json: UTC start
    {"finished", nullptr},             // manifest.json: UTC end
    {"seconds", nullptr},              // manifest.json info: wall time
    {"frames_per_second", nullptr},    // features manifest
    {"samples_per_second", nullptr},   // pretrain-lm manifest
    {"tokens_per_second", nullptr},    // metrics.jsonl, pretrain-lm manifest
    {"created", "bundle.json"},        // UTC time of the export
    {"bundle_sha256", "bundle.json"},  // bundle.json's hash of itself, so of "created"
    {"fingerprint", "result.json"},    // evaluate: SHA-256 of the options and of bundle.json
    // evaluate's steps.jsonl: what the process's caches supplied (the prefix KV cache and the
    // projected-frame cache, shared by the subjects' threads). They depend on which query came first
    // in this process, so on thread timing and on a resume, while the answers do not.
    {"reused_tokens", "steps.jsonl"},
    {"cached_frames", "steps.jsonl"},
    // manifest.json info: how this process got there (steps resumed from a checkpoint, subjects
    // already evaluated by a killed run, frames encoded now rather than kept in finished shards),
    // not what it wrote.
    {"resumed", "manifest.json"},
    {"evaluated", "manifest.json"},
    {"encoded_now", "manifest.json"},
};

bool volatile_key(const std::string& key, const std::string& file) {
  if (key.size() > 3 && key.compare(key.size() - 3, 3, "_ms") == 0) return true;
  for (const auto& v : kVolatileKeys)
    if (key == v.key && (!v.only_in || file == v.only_in)) return true;
  return false;
}

void strip_volatile(json& j, const std::string& file) {
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end();) {
      if (volatile_key(it.key(), file)) {
        it = j.erase(it);
      } else {
        strip_volatile(*it, file);
        ++it;
      }
    }
  } else if (j.is_array()) {
    for (auto& e : j) strip_volatile(e, file);
  }
}

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

std::string normalized_json(const std::string& text, const std::string& file) {
  json j = json::parse(text);
  strip_volatile(j, file);
  if (file == "manifest.json" && j.is_object()) {
    // Input hashes are of other steps' files (compared in their own folders, and every manifest holds
    // times); output hashes of JSON and Markdown files cover the volatile values compared apart.
    j.erase("inputs");
    if (j.contains("outputs") && j["outputs"].is_object()) {
      json kept = json::object();
      for (const auto& [k, v] : j["outputs"].items())
        if (!ends_with(k, ".json") && !ends_with(k, ".jsonl") && !ends_with(k, ".md")) kept[k] = v;
      j["outputs"] = kept;
    }
  }
  return j.dump();
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

// Markdown: the cells of table columns whose header names a latency are masked.
std::string normalized_markdown(const std::string& text) {
  std::string out;
  std::vector<bool> masked;
  for (const auto& line : lines_of(text)) {
    if (line.empty() || line[0] != '|') {
      masked.clear();
      out += line + "\n";
      continue;
    }
    std::vector<std::string> cells;
    std::string cell;
    for (std::size_t i = 1; i < line.size(); ++i) {
      if (line[i] == '|') {
        cells.push_back(cell);
        cell.clear();
      } else {
        cell += line[i];
      }
    }
    if (masked.empty())  // the header row of a table
      for (const auto& c : cells) masked.push_back(c.find("latency") != std::string::npos);
    for (std::size_t i = 0; i < cells.size(); ++i) out += "|" + (i < masked.size() && masked[i] ? "~" : cells[i]);
    out += "|\n";
  }
  return out;
}

// A file's bytes with the volatile values taken out (the bytes themselves for any other file).
std::string normalized(const fs::path& file) {
  const std::string text = read_text_file(file);
  const std::string name = file.filename().string();
  try {
    if (ends_with(name, ".json")) return normalized_json(text, name);
    if (ends_with(name, ".jsonl")) {
      std::string out;
      for (const auto& l : lines_of(text)) out += normalized_json(l, name) + "\n";
      return out;
    }
  } catch (const json::exception& e) {
    return "not valid JSON (" + std::string(e.what()) + ")";
  }
  if (ends_with(name, ".md")) return normalized_markdown(text);
  return text;
}

// checkpoint/optimizer.pt is not compared byte for byte: libtorch 1.13 saves an optimizer's state
// keyed by the parameters' TensorImpl addresses ("0x5578eb754010") in the order of a hash map over
// them, so two processes write different bytes for the same state, uninterrupted runs too (load
// maps the keys back by position). What it holds is checked through the weights trained after a
// resume (model.pt, and the steps' final weights), which must be equal bit for bit.
constexpr const char* kOptimizerArchive = "optimizer.pt";

bool runner_record(const std::string& name) {
  return name == "run_step.json" || name == "run_step.log" || name == "log.txt";
}
bool temporary(const std::string& name) { return !name.empty() && name[0] == '.'; }
// A path inside a staging folder or a lock that no finished step keeps: export assembles the bundle
// in "<out>.partial/" beside its lock "<out>.lock" and renames it into place last; features writes
// its shards in "<out>.parts/", merges them into <out> and removes the folder.
bool staging(const std::string& relative) {
  for (const auto& part : fs::path(relative)) {
    const std::string p = part.string();
    if (temporary(p) || ends_with(p, ".partial") || ends_with(p, ".lock") || ends_with(p, ".parts")) return true;
  }
  return false;
}

// Regular files under `dir`, relative, except the runner's records and logs.
std::set<std::string> files_under(const fs::path& dir) {
  std::set<std::string> out;
  if (!fs::is_directory(dir)) return out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file() && !runner_record(e.path().filename().string()))
      out.insert(fs::relative(e.path(), dir).string());
  return out;
}

// Differences between a finished step folder and the reference's (empty: equal).
std::vector<std::string> compare_finished(const fs::path& got, const fs::path& want) {
  std::vector<std::string> problems;
  const auto g = files_under(got), w = files_under(want);
  for (const auto& f : g) {
    if (!w.count(f)) {
      problems.push_back(
          f + (temporary(fs::path(f).filename().string()) ? ": temporary left behind" : ": not in the reference"));
    } else if (fs::path(f).filename() == kOptimizerArchive) {
      continue;  // see kOptimizerArchive
    } else if (const std::string a = normalized(got / f), b = normalized(want / f); a != b) {
      // For JSON, where (the first JSON Patch path from the reference to this run's file).
      std::string where;
      if (ends_with(f, ".json")) try {
          const json patch = json::diff(json::parse(b), json::parse(a));
          if (!patch.empty()) where = " (first at " + patch[0].value("path", std::string("?")) + ")";
        } catch (const json::exception&) {
        }
      problems.push_back(f + ": differs from the reference" + where);
    }
  }
  for (const auto& f : w)
    if (!g.count(f)) problems.push_back(f + ": missing (the reference has it)");
  return problems;
}

// Files of an unfinished step folder that look finished but are not the reference's.
std::vector<std::string> compare_unfinished(const fs::path& got, const fs::path& want) {
  std::vector<std::string> problems;
  for (const auto& f : files_under(got)) {
    const std::string name = fs::path(f).filename().string();
    if (staging(f) || f.rfind("checkpoint/", 0) == 0 || f.find("/checkpoint/") != std::string::npos)
      continue;  // not final-named: replaced at every save, compared once the step is done
    if (!fs::exists(want / f)) {
      problems.push_back(f + ": not in the reference");
      continue;
    }
    if (ends_with(name, ".jsonl")) {  // appended while the step runs: its complete lines so far
      const std::string text = read_text_file(got / f);
      auto lines = lines_of(text);
      if (!text.empty() && text.back() != '\n') lines.pop_back();  // the line being written
      const auto ref = lines_of(read_text_file(want / f));
      bool prefix = lines.size() <= ref.size();
      for (std::size_t i = 0; prefix && i < lines.size(); ++i) {
        try {
          prefix = normalized_json(lines[i], name) == normalized_json(ref[i], name);
        } catch (const json::exception&) {
          prefix = false;
        }
      }
      if (!prefix) problems.push_back(f + ": its lines are not the reference's first lines");
      continue;
    }
    if (normalized(got / f) != normalized(want / f)) problems.push_back(f + ": final name, not the reference's");
  }
  return problems;
}

int env_int(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : fallback;
}

// A process that still runs (a zombie does not).
bool alive(int pid) {
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string text;
  if (!std::getline(stat, text)) return false;
  const auto paren = text.rfind(')');
  return paren != std::string::npos && paren + 2 < text.size() && text[paren + 2] != 'Z';
}

struct StepRecord {
  std::string status;  // run_step.json's status ("" when absent)
  int pid = 0;
};
StepRecord read_record(const fs::path& folder) {
  StepRecord r;
  const fs::path f = folder / "run_step.json";
  if (!fs::exists(f)) return r;
  try {
    const json j = json::parse(read_text_file(f));  // written atomically
    r.status = j.value("status", "");
    r.pid = j.value("pid", 0);
  } catch (const std::exception&) {
  }
  return r;
}

// `ragruss run` in the background.
class BackgroundRun {
 public:
  explicit BackgroundRun(const std::string& command_line)
      : thread_([this, command_line] {
          try {
            result_ =
                experiment::run_child({"/bin/sh", "-c", command_line}, "", out_, {}, [this](int pid) { pid_ = pid; });
          } catch (const std::exception& e) {
            out_ << "run_child: " << e.what() << "\n";
            result_.exit_code = -1;
          }
          done_ = true;
        }) {}
  ~BackgroundRun() {
    if (!thread_.joinable()) return;
    if (!done_ && pid_ > 0) ::kill(pid_, SIGKILL);
    thread_.join();
  }
  bool done() const { return done_; }
  int pid() const { return pid_; }
  experiment::ChildResult wait() {
    if (thread_.joinable()) thread_.join();
    return result_;
  }
  std::string output() {
    wait();
    return out_.str();
  }

 private:
  std::ostringstream out_;
  std::atomic<int> pid_{0};
  std::atomic<bool> done_{false};
  experiment::ChildResult result_;
  std::thread thread_;  // last: starts once the members above exist
};

struct Target {
  std::string step;
  bool runner = false;  // kill `ragruss run` (true) or the step's own process
  double delay_s = 0;   // after the step's process appears
};

struct Tally {
  int tried = 0, killed = 0, late = 0, not_reached = 0;
};

void sleep_ms(int ms) { std::this_thread::sleep_for(std::chrono::milliseconds(ms)); }

}  // namespace

TEST(KillAnywhere, EveryLongStepResumesToTheUninterruptedOutputs) {
  ASSERT_FALSE(test::ragruss_binary().empty()) << "RAGRUSS_BINARY not set (run through ctest)";
  const int seed = env_int("RAGRUSS_KILL_SEED", 23);
  const int points = env_int("RAGRUSS_KILL_POINTS", 1);
  const int run_points = env_int("RAGRUSS_KILL_RUN_POINTS", 2);
  const char* steps_env = std::getenv("RAGRUSS_KILL_STEPS");
  const bool every_step = steps_env && std::string(steps_env) == "all";
  std::vector<std::string> steps;
  for (const auto& s : test::kMiniSteps)
    if (every_step || kLongSteps.count(s)) steps.push_back(s);
  const auto t_start = Clock::now();

  // The reference: one uninterrupted run, moved aside so the killed run writes the same paths (some
  // files hold absolute paths of their inputs).
  test::Mini m;
  const auto ref = m.run("");
  ASSERT_EQ(ref.exit_code, 0) << ref.output;
  std::map<std::string, double> seconds;
  const json ref_summary = m.summary();
  for (const auto& st : ref_summary["steps"]) seconds[st["step"].get<std::string>()] = st["seconds"].get<double>();
  const fs::path reference = m.dir / "reference";
  fs::rename(m.runs, reference);
  const fs::path got_dir = m.runs / "mini", want_dir = reference / "mini";
  const double reference_s = std::chrono::duration<double>(Clock::now() - t_start).count();

  // The kill plan, in pipeline order; within a step, the step's kills and `ragruss run`'s shuffled.
  std::mt19937_64 rng(static_cast<std::uint64_t>(seed));
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<int> runner_kills(steps.size(), 0);
  {
    std::vector<std::size_t> order(steps.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::shuffle(order.begin(), order.end(), rng);
    for (int k = 0; k < run_points; ++k) ++runner_kills[order[static_cast<std::size_t>(k) % order.size()]];
  }
  std::vector<Target> targets;
  for (std::size_t i = 0; i < steps.size(); ++i) {
    std::vector<Target> here;
    for (int k = 0; k < points + runner_kills[i]; ++k)
      here.push_back({steps[i], k >= points, unit(rng) * seconds.at(steps[i])});
    std::shuffle(here.begin(), here.end(), rng);
    targets.insert(targets.end(), here.begin(), here.end());
  }

  std::map<std::string, Tally> tally;  // "<step>" (its process) or "<step> (ragruss run)"
  std::vector<std::string> failures;
  std::set<std::string> seen;  // problems reported once, after the first kill that shows them
  std::set<int> dead;          // step processes killed (run_step.json may still name one)
  std::unique_ptr<BackgroundRun> run;
  auto step_done = [&](const std::string& step) {
    const fs::path folder = got_dir / step;
    if (!fs::exists(folder / manifest_of(step))) return false;
    const StepRecord r = read_record(folder);
    return r.status != "running" || dead.count(r.pid) || !alive(r.pid);
  };
  // After a kill, with no `ragruss run` left: no step folder may look finished before it is.
  auto check_folders = [&](const std::string& after) {
    for (const auto& step : test::kMiniSteps) {
      const fs::path folder = got_dir / step;
      if (!fs::exists(folder)) continue;
      const bool finished = fs::exists(folder / manifest_of(step));
      const auto problems =
          finished ? compare_finished(folder, want_dir / step) : compare_unfinished(folder, want_dir / step);
      for (const auto& p : problems) {
        const std::string problem = step + (finished ? " (finished)" : " (unfinished)") + ": " + p;
        if (seen.insert(problem).second) failures.push_back("after the " + after + ": " + problem);
      }
    }
  };

  for (const auto& t : targets) {
    const std::string name = t.step + (t.runner ? " (ragruss run)" : "");
    Tally& tl = tally[name];
    ++tl.tried;
    std::ostringstream what;
    what << "kill of " << name << " at " << std::fixed << std::setprecision(2) << t.delay_s << " s";
    if (step_done(t.step)) {
      ++tl.not_reached;
      std::cout << what.str() << ": not reached (the step had finished)" << std::endl;
      continue;
    }
    if (!run) run = std::make_unique<BackgroundRun>(m.command(""));
    // Wait for a new process of the step.
    const fs::path folder = got_dir / t.step;
    int child = 0;
    while (child == 0 && !run->done() && !step_done(t.step)) {
      const StepRecord r = read_record(folder);
      if (r.status == "running" && r.pid > 0 && !dead.count(r.pid) && alive(r.pid)) {
        child = r.pid;
      } else {
        sleep_ms(5);
      }
    }
    if (child == 0) {
      if (run->done()) {
        const auto res = run->wait();
        if (res.exit_code != 0) {
          failures.push_back(what.str() + ": `ragruss run` failed before the step ran again:\n" + run->output());
          break;
        }
        run.reset();
      }
      ++tl.not_reached;
      std::cout << what.str() << ": not reached (the step had finished)" << std::endl;
      continue;
    }
    const auto deadline = Clock::now() + std::chrono::duration<double>(t.delay_s);
    while (Clock::now() < deadline && alive(child)) sleep_ms(2);
    bool late = false;
    if (t.runner) {
      ::kill(run->pid(), SIGKILL);
      const auto res = run->wait();
      late = res.signal != SIGKILL;  // it had finished the whole experiment
      run.reset();
      // The runner's death sends the step SIGTERM (PR_SET_PDEATHSIG): wait until it is gone.
      for (int i = 0; i < 12000 && alive(child); ++i) sleep_ms(5);
      if (alive(child)) {
        failures.push_back(what.str() + ": the step's process " + std::to_string(child) +
                           " still runs 60 s after `ragruss run` was killed");
        ::kill(child, SIGKILL);
      }
      late = late || fs::exists(folder / manifest_of(t.step));
    } else {
      ::kill(child, SIGKILL);
      // The runner records the kill (status "killed") and stops, or the step had finished.
      std::string status;
      for (;;) {
        const StepRecord r = read_record(folder);
        status = r.status;
        if (status != "running" || r.pid != child || run->done()) break;
        sleep_ms(5);
      }
      if (status != "killed" && status != "finished") {
        failures.push_back(what.str() + ": `ragruss run` stopped with the step's status \"" + status + "\":\n" +
                           run->output());
        break;
      }
      if (status == "killed") {
        const auto res = run->wait();
        const std::string out = run->output();
        if (res.exit_code != 1 || out.find("was killed by signal 9") == std::string::npos)
          failures.push_back(what.str() + ": `ragruss run` exited " + std::to_string(res.exit_code) +
                             " without naming the kill:\n" + out);
        run.reset();
      } else {
        late = true;  // it had finished; the run goes on
      }
    }
    dead.insert(child);
    if (late) {
      ++tl.late;
    } else {
      ++tl.killed;
    }
    if (!run) check_folders(what.str());
    std::cout << std::fixed << std::setprecision(1) << std::chrono::duration<double>(Clock::now() - t_start).count()
              << " s: " << what.str() << ": " << (late ? "landed after the step finished" : "killed mid-step")
              << std::endl;
  }

  // The rest of the experiment, uninterrupted.
  if (!run) run = std::make_unique<BackgroundRun>(m.command(""));
  const auto last = run->wait();
  ASSERT_EQ(last.exit_code, 0) << run->output();
  run.reset();
  for (const auto& step : test::kMiniSteps)
    for (const auto& p : compare_finished(got_dir / step, want_dir / step))
      failures.push_back("the finished run: " + step + ": " + p);
  if (normalized(got_dir / "experiment.yaml") != normalized(want_dir / "experiment.yaml"))
    failures.push_back("the finished run: experiment.yaml differs");
  auto top_level = [](const fs::path& dir) {
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
    return names;
  };
  for (const auto& n : top_level(got_dir))  // e.g. a <step>.previous: a key that changed on the way
    if (!top_level(want_dir).count(n)) failures.push_back("the finished run: " + n + ": not in the reference");

  std::cout << "kill anywhere (seed " << seed << ", " << points << " kills per step, " << run_points
            << " of ragruss run): reference run " << std::fixed << std::setprecision(1) << reference_s << " s, in all "
            << std::chrono::duration<double>(Clock::now() - t_start).count() << " s\n";
  std::cout << "| step | kill points tried | killed mid-step | landed after it finished | not reached |\n"
               "|---|---|---|---|---|\n";
  for (const auto& step : steps)
    for (const std::string name : {step, step + " (ragruss run)"})
      if (tally.count(name)) {
        const Tally& tl = tally[name];
        std::cout << "| " << name << " | " << tl.tried << " | " << tl.killed << " | " << tl.late << " | "
                  << tl.not_reached << " |\n";
      }
  std::cout << (failures.empty() ? "every kill point survived: identical outputs, nothing finished-looking early\n"
                                 : "FAILURES:\n");
  for (const auto& f : failures) ADD_FAILURE() << f;
}
