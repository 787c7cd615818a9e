#include "ragruss/experiment/report.h"

#include <algorithm>
#include <chrono>
#include <fstream>
#include <iomanip>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "ragruss/core/fileio.h"
#include "ragruss/core/manifest.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace ragruss::experiment {

namespace {

// The parsed JSON file, or null when it is missing or not JSON (a report never fails on a step file).
json read_json(const fs::path& file) {
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) return nullptr;
  try {
    return json::parse(read_text_file(file));
  } catch (const std::exception&) {
    return nullptr;
  }
}

std::string read_text_or_empty(const fs::path& file) {
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) return "";
  try {
    return read_text_file(file);
  } catch (const std::exception&) {
    return "";
  }
}

// A markdown file placed under a level-3 heading: its headings go two levels down.
std::string demote_headings(const std::string& text) {
  std::istringstream in(text);
  std::ostringstream out;
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line[0] == '#') line = "##" + line;
    out << line << "\n";
  }
  return out.str();
}

std::string escape_cell(std::string s) {
  for (std::size_t p = s.find('|'); p != std::string::npos; p = s.find('|', p + 2)) s.replace(p, 1, "\\|");
  return s;
}

std::string fixed(double v, int digits) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(digits) << v;
  return os.str();
}

std::string shell_quote(const std::string& s) {
  if (!s.empty() && s.find_first_not_of("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-./=:,@+") ==
                        std::string::npos)
    return s;
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

std::string count_text(const json& v) {
  if (v.is_number_integer() || v.is_number_unsigned()) return std::to_string(v.get<long long>());
  if (v.is_number()) return fixed(v.get<double>(), 1);
  return "";
}

// Lines of `ragruss info` worth a report: the version line, thread settings, and torch's build
// facts (BLAS, LAPACK, version, CPU capability), not its whole compiler line.
std::vector<std::string> info_facts(const std::string& info) {
  std::vector<std::string> out;
  std::istringstream in(info);
  std::string line;
  while (std::getline(in, line)) {
    const auto first = line.find_first_not_of(' ');
    if (first == std::string::npos) continue;
    const std::string t = line.substr(first);
    if (t.rfind("ragruss ", 0) == 0 || t.find("threads") != std::string::npos) {
      out.push_back(t);
    } else if (t.rfind("- CPU capability", 0) == 0) {
      out.push_back("torch " + t.substr(2));
    } else if (t.rfind("- Build settings:", 0) == 0) {
      std::string facts;
      for (const char* key :
           {"TORCH_VERSION=", "BLAS_INFO=", "LAPACK_INFO=", "USE_MKLDNN=", "USE_OPENMP=", "USE_CUDA="}) {
        const auto p = t.find(key);
        if (p == std::string::npos) continue;
        const auto end = t.find(',', p);
        facts += (facts.empty() ? "" : ", ") + t.substr(p, end == std::string::npos ? std::string::npos : end - p);
      }
      if (!facts.empty()) out.push_back("torch build: " + facts);
    }
  }
  return out;
}

void dataset_section(std::ostream& os, const std::string& step, const json& info) {
  os << "### " << step << "\n\n";
  if (info.contains("subjects") && info["subjects"].is_object()) {
    for (const char* split : {"train", "test"}) {
      if (!info["subjects"].contains(split) || !info["subjects"][split].is_array()) continue;
      const auto& list = info["subjects"][split];
      std::string names;
      for (const auto& n : list)
        names += (names.empty() ? "" : ", ") + (n.is_string() ? n.get<std::string>() : n.dump());
      os << "- " << split << " subjects (" << list.size() << "): " << names << "\n";
    }
  }
  if (info.contains("frames")) os << "- frames: " << count_text(info["frames"]) << "\n";
  if (info.contains("windows") && info["windows"].is_object()) {
    os << "- windows:";
    for (const auto& [k, v] : info["windows"].items()) os << " " << k << " " << count_text(v);
    os << "\n";
  }
  if (info.contains("triplets")) os << "- triplets: " << count_text(info["triplets"]) << "\n";
  const json& sc = info["stage_counts"];
  if (!sc.is_object() || sc.empty()) {
    os << "\n";
    return;
  }
  // Columns: each dataset's splits (A train, A test, B train, ...), or one column where the counts
  // are per stage only; rows: every stage seen.
  std::vector<std::pair<std::string, const json*>> columns;
  std::vector<std::string> stages;
  std::set<std::string> seen;
  auto add_column = [&](const std::string& name, const json& counts) {
    columns.emplace_back(name, &counts);
    for (const auto& [stage, n] : counts.items())
      if (n.is_number() && seen.insert(stage).second) stages.push_back(stage);
  };
  bool flat = true;
  for (const auto& [k, v] : sc.items()) flat = flat && v.is_number();
  if (flat) {
    add_column("count", sc);
  } else {
    for (const auto& [ds, splits] : sc.items()) {
      if (!splits.is_object()) continue;
      std::string name = ds;
      std::transform(name.begin(), name.end(), name.begin(), [](unsigned char c) { return std::toupper(c); });
      for (const char* split : {"train", "test"})
        if (splits.contains(split) && splits[split].is_object()) add_column(name + " " + split, splits[split]);
    }
  }
  if (columns.empty()) {
    os << "\n";
    return;
  }
  os << "\n| stage |";
  for (const auto& c : columns) os << " " << c.first << " |";
  os << "\n|---|";
  for (std::size_t i = 0; i < columns.size(); ++i) os << "---:|";
  os << "\n";
  std::vector<long long> totals(columns.size(), 0);
  for (const auto& stage : stages) {
    os << "| " << escape_cell(stage) << " |";
    for (std::size_t i = 0; i < columns.size(); ++i) {
      const json& v = *columns[i].second;
      if (v.contains(stage) && v[stage].is_number()) {
        os << " " << count_text(v[stage]) << " |";
        totals[i] += v[stage].get<long long>();
      } else {
        os << " 0 |";
      }
    }
    os << "\n";
  }
  os << "| **total** |";
  for (const long long t : totals) os << " **" << t << "** |";
  os << "\n\n";
}

// PNG files under a step folder (sorted, relative to it), at most `limit`; `total` counts all.
std::vector<std::string> figures(const fs::path& folder, std::size_t limit, std::size_t& total) {
  std::vector<std::string> all;
  std::error_code ec;
  for (fs::recursive_directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    if (it->is_regular_file(ec) && it->path().extension() == ".png")
      all.push_back(fs::relative(it->path(), folder).string());
  }
  std::sort(all.begin(), all.end());
  total = all.size();
  if (all.size() > limit) all.resize(limit);
  return all;
}

}  // namespace

std::string cpu_description() {
  std::ifstream in("/proc/cpuinfo");
  std::string line, model;
  int count = 0;
  while (std::getline(in, line)) {
    if (line.rfind("processor", 0) == 0) ++count;
    if (model.empty() && line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) model = line.substr(line.find_first_not_of(" \t", colon + 1));
    }
  }
  if (count == 0) return "";
  return (model.empty() ? std::string("unknown CPU model") : model) + ", " + std::to_string(count) + " logical CPUs";
}

std::string render_report(const ReportRequest& r) {
  std::ostringstream os;
  const json summary = read_json(r.dir / "run_summary.json");
  os << "# Experiment " << r.experiment_name << "\n\n";
  os << "Experiment file `" << r.experiment_file << "`, outputs in `" << r.dir.string() << "`; report written "
     << utc_timestamp(std::chrono::system_clock::now()) << " by `ragruss run`.";
  int ran = 0, skipped = 0;
  for (const auto& o : r.steps) {
    ran += o.action == StepAction::kRun;
    skipped += o.action == StepAction::kSkip;
  }
  os << " This run: " << ran << " steps ran, " << skipped << " were done before.";
  if (summary.is_object() && summary.contains("seconds"))
    os << " Wall time of this run: " << fixed(summary["seconds"].get<double>(), 1) << " s.";
  os << "\n\n";
  if (!r.error.empty()) os << "**The run stopped:** " << r.error << "\n\n";

  // ---- steps
  os << "## Steps\n\n"
     << "Wall time: of the run that produced the step's folder (for a step done before, its earlier run).\n\n"
     << "| step | command | this run | why | wall time (s) | finished |\n|---|---|---|---|---:|---|\n";
  double total_seconds = 0;
  for (std::size_t i = 0; i < r.steps.size(); ++i) {
    const StepOutcome& o = r.steps[i];
    const std::string command = i < r.commands.size() ? r.commands[i] : "";
    std::string seconds, finished;
    if (!command.empty()) {
      const json rs = read_json(o.folder / "run_step.json");
      if (rs.is_object() && rs.value("status", "") == "finished") {
        if (rs.contains("seconds") && rs["seconds"].is_number()) {
          seconds = fixed(rs["seconds"].get<double>(), 1);
          total_seconds += rs["seconds"].get<double>();
        }
        finished = rs.value("finished", "");
      } else if (rs.is_object()) {
        finished = rs.value("status", "");
      }
    }
    os << "| " << o.name << " | " << (command.empty() ? "(path)" : command) << " | " << action_name(o.action) << " | "
       << escape_cell(o.reason) << " | " << seconds << " | " << finished << " |\n";
  }
  os << "| **all steps** | | | | **" << fixed(total_seconds, 1) << "** | |\n\n";

  // ---- datasets
  std::ostringstream datasets;
  for (std::size_t i = 0; i < r.steps.size(); ++i) {
    const json m = read_json(r.steps[i].folder / "manifest.json");
    if (m.is_object() && m.contains("info") && m["info"].is_object() && m["info"].contains("stage_counts"))
      dataset_section(datasets, r.steps[i].name, m["info"]);
  }
  if (!datasets.str().empty())
    os << "## Datasets\n\nCounts per stage (and split) from the manifest.json of each step that records them "
          "(dataset: A retriever windows, B projector samples, C instruction samples).\n\n"
       << datasets.str();

  // ---- tables and figures
  std::ostringstream results;
  for (std::size_t i = 0; i < r.steps.size(); ++i) {
    const StepOutcome& o = r.steps[i];
    if (i < r.commands.size() && r.commands[i].empty()) continue;  // a path step's files are not results
    for (const auto& name : kReportTables) {
      const std::string text = read_text_or_empty(o.folder / name);
      if (text.empty()) continue;
      results << "### " << o.name << ": " << name << "\n\n(`" << (fs::path(o.name) / name).string() << "`)\n\n"
              << demote_headings(text) << "\n";
    }
    std::size_t total = 0;
    const auto pngs = figures(o.folder, kReportMaxFigures, total);
    if (!pngs.empty()) {
      results << "### " << o.name << ": figures\n\n";
      for (const auto& p : pngs) results << "- [" << p << "](" << (fs::path(o.name) / p).string() << ")\n";
      if (total > pngs.size()) results << "- ... and " << total - pngs.size() << " more under `" << o.name << "/`\n";
      results << "\n";
    }
  }
  if (!results.str().empty()) os << "## Results\n\n" << results.str();

  // ---- environment
  os << "## Environment\n\n";
  for (const auto& f : info_facts(r.info_text)) os << "- " << f << "\n";
  os << "- threads per step: " << (r.threads.empty() ? std::string("all cores (--threads not given)") : r.threads)
     << "\n";
  const std::string cpu = cpu_description();
  if (!cpu.empty()) os << "- CPU: " << cpu << "\n";
  os << "\n";

  // ---- reproduce
  os << "## Reproduce\n\n"
     << "From the repository at the commit above, after the build (`make build`):\n\n```sh\n"
     << r.reproduce << "\n```\n\nEach step's own command line (`ragruss run` runs these; the same are in each "
     << "folder's run_step.json):\n\n```sh\n";
  for (std::size_t i = 0; i < r.steps.size(); ++i) {
    if (i < r.commands.size() && r.commands[i].empty()) {
      os << "# " << r.steps[i].name << ": existing path " << r.steps[i].folder.string() << "\n";
      continue;
    }
    const json rs = read_json(r.steps[i].folder / "run_step.json");
    if (!rs.is_object() || !rs.contains("argv") || !rs["argv"].is_array()) continue;
    os << "ragruss";
    for (const auto& a : rs["argv"]) os << " " << shell_quote(a.is_string() ? a.get<std::string>() : a.dump());
    os << "\n";
  }
  os << "```\n";
  return os.str();
}

fs::path write_report(const ReportRequest& request) {
  const fs::path file = request.dir / "report.md";
  write_file_atomic(file, render_report(request));
  return file;
}

}  // namespace ragruss::experiment
