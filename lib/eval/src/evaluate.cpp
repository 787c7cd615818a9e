// The `ragruss evaluate` step: every mode on every subject, per-step logs, figures, the table.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <functional>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/parallel.h"
#include "ragruss/core/progress.h"
#include "ragruss/core/resources.h"
#include "ragruss/demo/palette.h"
#include "ragruss/eval/closed_loop.h"
#include "ragruss/sim/frame_png.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::eval {

namespace {

inline constexpr const char* kReferenceFormat = "ragruss.reference_table";
inline constexpr const char* kSubjectResultFormat = "ragruss.closed_loop_subject";

struct ReferenceRow {
  std::string mode;            // our mode name it compares with, e.g. "rag@2"
  std::string label;           // the paper's row name
  std::vector<double> values;  // per column, percent
  double average = 0.0;        // percent
  template <class V>
  void fields(V& v) {
    v("mode", mode, config::required);
    v("label", label, config::required);
    v("values", values, config::between(0.0, 100.0));
    v("average", average, config::between(0.0, 100.0));
  }
};

struct ReferenceTable {
  std::string format = kReferenceFormat;
  int format_version = 1;
  std::string source;
  std::vector<std::string> columns;  // stage texts
  std::vector<ReferenceRow> rows;
  template <class V>
  void fields(V& v) {
    v("format", format, config::one_of({kReferenceFormat}));
    v("format_version", format_version, config::between(1, 1));
    v("source", source);
    v("columns", columns);
    v("rows", rows);
  }
  void validate() const {
    for (std::size_t i = 0; i < rows.size(); ++i)
      RAGRUSS_CHECK(rows[i].values.size() == columns.size(), "rows[" << i << "].values: " << rows[i].values.size()
                                                                     << " values for " << columns.size() << " columns");
  }
};

// Distinct BGR colours per stage (tab10, as the demonstrations' plots), grey for "invalid" (0).
cv::Scalar stage_color(int stage) {  // BGR
  const auto c = demo::stage_rgb(stage);
  return cv::Scalar(c[2], c[1], c[0]);
}
cv::Scalar light(const cv::Scalar& c) {
  return cv::Scalar(255 - (255 - c[0]) * 0.25, 255 - (255 - c[1]) * 0.25, 255 - (255 - c[2]) * 0.25);
}

// Every step's I_t as frames/0000.png, 0001.png, ...
void write_frames(const fs::path& dir, const LoopResult& r, const sim::ProbeOptions& probe) {
  for (std::size_t t = 0; t < r.frames.size(); ++t) {
    char name[32];
    std::snprintf(name, sizeof name, "%04zu.png", t);
    sim::write_frame_png(dir / name, r.frames[t].data(), probe.rows, probe.columns);
  }
}

void write_png(const fs::path& path, const LoopResult& r, const demo::StageRegions& regions,
               const workflow::Workflow& wf, const EvaluateOptions& o, const std::string& mode) {
  const int width = o.plot_width_px, height = o.plot_height_px, legend_w = 260, left = 60, top = 30, bottom = 40;
  const int thumb = o.thumbnail_px, thumb_h = thumb > 0 ? thumb + 24 : 0;
  cv::Mat img(height + thumb_h, width + legend_w, CV_8UC3, cv::Scalar(255, 255, 255));
  const int plot_w = width - left - 20, plot_h = height - top - bottom;
  const int n = std::max<int>(1, static_cast<int>(r.steps.size()));
  double lo = 1e300, hi = -1e300;
  for (const auto& s : r.steps) lo = std::min(lo, s.along_mm), hi = std::max(hi, s.along_mm);
  for (double z : regions.start_mm) lo = std::min(lo, z), hi = std::max(hi, z);
  if (!(hi > lo)) hi = lo + 1.0;
  const double pad = 0.05 * (hi - lo);
  lo -= pad;
  hi += pad;
  const double step_w = static_cast<double>(plot_w) / n;
  auto px = [&](double step, double z) {
    return cv::Point(left + static_cast<int>(std::lround((step + 0.5) * step_w)),
                     top + plot_h - static_cast<int>(std::lround((z - lo) / (hi - lo) * plot_h)));
  };
  // Ground truth: a light band per step in its stage's colour.
  for (std::size_t i = 0; i < r.steps.size(); ++i) {
    const int x0 = left + static_cast<int>(std::lround(i * step_w)),
              x1 = left + static_cast<int>(std::lround((i + 1) * step_w));
    cv::rectangle(img, cv::Point(x0, top), cv::Point(std::max(x0, x1 - 1), top + plot_h),
                  light(stage_color(r.steps[i].truth)), cv::FILLED);
  }
  cv::rectangle(img, cv::Point(left, top), cv::Point(left + plot_w, top + plot_h), cv::Scalar(0, 0, 0), 1);
  for (int s = 1; s <= regions.stage_count(); ++s) {
    const int y = px(0, regions.start_mm[s - 1]).y;
    for (int x = left; x < left + plot_w; x += 8)
      cv::line(img, cv::Point(x, y), cv::Point(std::min(x + 4, left + plot_w), y), stage_color(s), 1);
  }
  for (int t = 0; t <= 5; ++t) {
    const double z = lo + (hi - lo) * t / 5;
    std::ostringstream os;
    os.precision(0);
    os << std::fixed << z;
    cv::putText(img, os.str(), cv::Point(5, px(0, z).y + 4), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
    const int st = static_cast<int>(std::lround((n - 1) * t / 5.0));
    cv::putText(img, std::to_string(st), cv::Point(px(st, lo).x - 8, top + plot_h + 15), cv::FONT_HERSHEY_SIMPLEX, 0.4,
                cv::Scalar(0, 0, 0), 1);
  }
  cv::putText(img, "step", cv::Point(left + plot_w / 2, height - 8), cv::FONT_HERSHEY_SIMPLEX, 0.45,
              cv::Scalar(0, 0, 0), 1);
  cv::putText(img, r.subject + " [" + mode + "] (" + r.outcome + "): position along the vessel (mm) vs step",
              cv::Point(left, 20), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  // The trajectory, dots by predicted stage (rotating steps as squares).
  std::vector<cv::Point> pts;
  for (const auto& s : r.steps) pts.push_back(px(s.step, s.along_mm));
  if (pts.size() > 1) cv::polylines(img, pts, false, cv::Scalar(120, 120, 120), 1, cv::LINE_AA);
  for (std::size_t i = 0; i < r.steps.size(); ++i) {
    const cv::Scalar c = stage_color(r.steps[i].stage);
    if (r.steps[i].rotation_deg > 0.0)
      cv::rectangle(img, pts[i] - cv::Point(3, 3), pts[i] + cv::Point(3, 3), c, cv::FILLED);
    else
      cv::circle(img, pts[i], 3, c, cv::FILLED, cv::LINE_AA);
  }
  for (int s = 0; s <= wf.stage_count(); ++s) {
    const cv::Point p(width + 5, top + 8 + s * 22);
    cv::circle(img, p, 5, stage_color(s), cv::FILLED, cv::LINE_AA);
    const std::string name = s == 0 ? std::string("invalid answer") : std::to_string(s) + " " + wf.stage(s).name;
    cv::putText(img, name, p + cv::Point(10, 4), cv::FONT_HERSHEY_SIMPLEX, 0.35, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  cv::putText(img, "band: ground truth, dot: prediction", cv::Point(width + 5, top + 8 + (wf.stage_count() + 1) * 22),
              cv::FONT_HERSHEY_SIMPLEX, 0.35, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  // One frame per predicted stage: the first step predicting it.
  if (thumb > 0) {
    int x = left;
    for (int s = 1; s <= wf.stage_count() && x + thumb <= img.cols; ++s) {
      const auto it = std::find_if(r.steps.begin(), r.steps.end(), [&](const StepRecord& st) { return st.stage == s; });
      if (it == r.steps.end()) continue;
      const auto& f = r.frames[static_cast<std::size_t>(it->step)];
      const cv::Mat grey(o.probe.rows, o.probe.columns, CV_8UC1, const_cast<std::uint8_t*>(f.data()));
      cv::Mat small, bgr;
      cv::resize(grey, small, cv::Size(thumb, thumb), 0, 0, cv::INTER_AREA);
      cv::cvtColor(small, bgr, cv::COLOR_GRAY2BGR);
      bgr.copyTo(img(cv::Rect(x, height + 20, thumb, thumb)));
      cv::rectangle(img, cv::Rect(x, height + 20, thumb, thumb), stage_color(s), 2);
      cv::putText(img, std::to_string(s) + " @ " + std::to_string(it->step), cv::Point(x, height + 14),
                  cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
      x += thumb + 8;
    }
  }
  std::vector<std::uint8_t> png;
  RAGRUSS_CHECK(cv::imencode(".png", img, png), path.string() << ": PNG encoding failed");
  write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(png.data()), png.size()));
}

std::string steps_jsonl(const LoopResult& r, const workflow::Workflow& wf) {
  std::string out;
  for (const auto& s : r.steps) {
    nlohmann::json j;
    j["step"] = s.step;
    j["position_mm"] = s.position_mm;
    j["along_mm"] = s.along_mm;
    j["rotation_deg"] = s.rotation_deg;
    j["phase"] = demo::phase_name(s.phase);
    j["coverage"] = s.coverage;
    j["truth_stage"] = s.truth;
    j["truth"] = wf.stage(s.truth).name;
    j["text"] = s.decision.text;
    j["stage"] = s.stage;
    j["api"] = wf.valid_api(s.decision.api) ? nlohmann::json(wf.apis()[s.decision.api].name) : nlohmann::json(nullptr);
    j["executed_api"] = s.executed_api >= 0 ? nlohmann::json(wf.apis()[s.executed_api].name) : nlohmann::json(nullptr);
    j["invalid"] = s.invalid;
    j["extra"] = s.decision.extra;
    j["latency_ms"] = s.latency_ms;
    out += j.dump() + "\n";
  }
  return out;
}

std::string percent(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", 100.0 * x);
  return buf;
}
std::string number(double x, const char* fmt = "%.1f") {
  char buf[32];
  std::snprintf(buf, sizeof buf, fmt, x);
  return buf;
}
std::string signed_number(int x) { return (x > 0 ? "+" : "") + std::to_string(x); }

double percentile_of(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const std::size_t rank = static_cast<std::size_t>(std::ceil(p / 100.0 * v.size()));
  return v[std::min(v.size() - 1, rank == 0 ? 0 : rank - 1)];
}

std::string markdown(const nlohmann::json& table, const std::vector<std::string>& columns, const ReferenceTable* ref,
                     const std::vector<std::string>& modes, const MetricOptions& metrics) {
  std::ostringstream md;
  md << "# Closed-loop evaluation\n\n";
  md << "Subjects: " << table["subjects"].size() << " (";
  for (std::size_t i = 0; i < table["subjects"].size(); ++i)
    md << (i ? ", " : "") << table["subjects"][i].get<std::string>();
  md << "). Stages 1-3: % of the annotated steps recognised; the pass/fail columns: % of subjects passing; "
        "avg: mean of the six columns.";
  if (ref) md << " Rows marked (paper): " << ref->source << ".";
  md << "\n\n| mode |";
  for (const auto& c : columns) md << " " << c << " |";
  md << " avg | steps | invalid | failed | latency median / p95 (ms) |\n|---|";
  for (std::size_t i = 0; i < columns.size(); ++i) md << "---|";
  md << "---|---|---|---|---|\n";
  std::set<std::string> shown;
  auto paper_row = [&](const ReferenceRow& row) {
    md << "| " << row.label << " (paper) |";
    for (const auto& c : columns) {
      const auto it = std::find(ref->columns.begin(), ref->columns.end(), c);
      md << " " << (it == ref->columns.end() ? std::string("-") : number(row.values[it - ref->columns.begin()]))
         << " |";
    }
    md << " " << number(row.average) << " | | | | |\n";
  };
  for (const auto& mode : modes) {
    const auto& m = table["modes"][mode];
    md << "| " << mode << " |";
    for (const auto& c : columns) md << " " << percent(m["per_stage"][c].get<double>()) << " |";
    md << " " << percent(m["average"].get<double>()) << " | " << m["steps"].get<long>() << " | "
       << m["invalid_answers"].get<long>() << " | " << m["failures"].get<long>() << " | "
       << number(m["latency_ms"]["median"].get<double>(), "%.3g") << " / "
       << number(m["latency_ms"]["p95"].get<double>(), "%.3g") << " |\n";
    if (ref)
      for (const auto& row : ref->rows)
        if (row.mode == mode) {
          paper_row(row);
          shown.insert(row.mode);
        }
  }
  if (ref)
    for (const auto& row : ref->rows)
      if (!shown.count(row.mode)) paper_row(row);
  // A table of one cell per mode and subject, from the subject's result.
  auto per_subject = [&](const std::function<std::string(const nlohmann::json&)>& cell) {
    md << "\n\n| mode |";
    for (const auto& s : table["subjects"]) md << " " << s.get<std::string>() << " |";
    md << "\n|---|";
    for (std::size_t i = 0; i < table["subjects"].size(); ++i) md << "---|";
    md << "\n";
    for (const auto& mode : modes) {
      md << "| " << mode << " |";
      for (const auto& s : table["subjects"])
        md << " " << cell(table["modes"][mode]["subjects"][s.get<std::string>()]) << " |";
      md << "\n";
    }
  };
  md << "\nPer subject (average of the six columns, %; outcome):";
  per_subject([](const nlohmann::json& r) {
    return percent(r["average"].get<double>()) + " (" + r["outcome"].get<std::string>() + ")";
  });
  // When each later duration stage was first answered against when the probe entered it.
  std::vector<std::string> entries;
  for (std::size_t i = 1; i < metrics.duration_stages.size(); ++i) entries.push_back(metrics.duration_stages[i]);
  if (!entries.empty()) {
    md << "\nStage entries (first predicted minus first annotated step, per subject; negative: early; - : never):";
    for (std::size_t i = 0; i < entries.size(); ++i) md << (i ? " / " : " ") << entries[i];
    per_subject([&](const nlohmann::json& r) {
      std::string cell;
      for (std::size_t i = 0; i < entries.size(); ++i) {
        const auto& off = r["details"][entries[i]]["entry_offset_steps"];
        cell += (i ? " / " : "") + (off.is_null() ? std::string("-") : signed_number(off.get<int>()));
      }
      return cell;
    });
  }
  // How far past its waypoint each recognition stage was first answered (an early answer fails it
  // however close it came), and the rotation of the final view.
  md << "\nCompletion calls (mm past the waypoint at the first answer, per subject; negative: early; - : never):";
  for (std::size_t i = 0; i < metrics.recognition_stages.size(); ++i)
    md << (i ? " / " : " ") << metrics.recognition_stages[i];
  md << "; the final view's rotation (degrees)";
  per_subject([&](const nlohmann::json& r) {
    // A result written before these keys existed (a resumed run) shows "-".
    auto detail = [&](const std::string& stage, const char* key, const char* fmt) {
      const nlohmann::json d = r.value("details", nlohmann::json::object()).value(stage, nlohmann::json::object());
      return d.contains(key) && d[key].is_number() ? number(d[key].get<double>(), fmt) : std::string("-");
    };
    std::string cell;
    for (const auto& name : metrics.recognition_stages) cell += detail(name, "waypoint_margin_mm", "%+.1f") + " / ";
    return cell + detail(metrics.final_view_stage, "final_rotation_deg", "%.0f");
  });
  return md.str();
}

}  // namespace

void add_builtin_policies(EvaluateRequest& request) {
  PolicyFactory other = request.factory;
  const PolicyFactory builtin = builtin_policy_factory();
  request.factory = [other, builtin](const std::string& mode, const PolicyContext& ctx) -> Policy {
    if (is_builtin_mode(mode) || !other) return builtin(mode, ctx);
    return other(mode, ctx);
  };
  for (const auto& m : builtin_modes())
    if (std::find(request.known_modes.begin(), request.known_modes.end(), m) == request.known_modes.end())
      request.known_modes.push_back(m);
}

EvaluateSummary run_evaluate(const EvaluateRequest& request_in) {
  EvaluateRequest request = request_in;
  if (!request.factory) {
    request.factory = builtin_policy_factory();
    if (request.known_modes.empty()) request.known_modes = builtin_modes();
  }
  // The window: the policies' own unless the options name one (config.yaml records the resolved one).
  int& window = request.options.loop.window_frames;
  window = resolved_window_frames(request.options.loop, request.policy_window_frames);
  if (request.policy_window_frames > 0 && window != request.policy_window_frames) {  // named in the options
    RAGRUSS_LOG(warn, "evaluate: loop.window_frames " << window << " differs from the " << request.policy_window_frames
                                                      << " frames the policies were trained on (their dataset's "
                                                         "window); using "
                                                      << window);
  }
  const EvaluateOptions& o = request.options;
  RAGRUSS_CHECK(
      !request.modes.empty(), "evaluate: no modes given (known: " << [&] {
        std::string s;
        for (const auto& m : request.known_modes) s += (s.empty() ? "" : ", ") + m;
        return s;
      }() << ")");
  for (std::size_t i = 0; i < request.modes.size(); ++i) {
    const std::string& mode = request.modes[i];
    std::string known;
    for (const auto& m : request.known_modes) known += (known.empty() ? "" : ", ") + m;
    RAGRUSS_CHECK(std::find(request.known_modes.begin(), request.known_modes.end(), mode) != request.known_modes.end(),
                  "evaluate: unknown mode \"" << mode << "\" (known: " << known << ")");
    RAGRUSS_CHECK(!mode.empty() && mode.find('/') == std::string::npos && mode != "." && mode != "..",
                  "evaluate: mode \"" << mode << "\" cannot name a folder");
    for (std::size_t j = 0; j < i; ++j)
      RAGRUSS_CHECK(request.modes[j] != mode, "evaluate: mode \"" << mode << "\" given twice");
  }
  const workflow::Workflow wf = workflow::Workflow::load(resolve_path(o.workflow));
  const std::vector<std::string> columns = metric_columns(o.metrics);
  for (const auto& c : columns)
    RAGRUSS_CHECK(wf.find_stage(c) > 0, "metrics: unknown stage \"" << c << "\" (known: " << wf.stage_list() << ")");
  ReferenceTable reference;
  const bool have_reference = !o.reference.empty();
  if (have_reference) {
    const fs::path file = resolve_path(o.reference);
    config::read(config::load_file(file), reference);
  }

  RAGRUSS_CHECK_FOUND(fs::is_directory(request.subjects_dir), request.subjects_dir.string()
                                                                  << ": subjects folder not found");
  std::vector<fs::path> dirs = volume::list_subjects(request.subjects_dir);
  RAGRUSS_CHECK(!dirs.empty(), request.subjects_dir.string()
                                   << ": no subject folders (folders holding annotation.yaml)");
  if (!request.subject_ids.empty()) {
    std::vector<fs::path> chosen;
    for (const auto& id : request.subject_ids) {
      const auto it = std::find_if(dirs.begin(), dirs.end(), [&](const fs::path& d) { return d.filename() == id; });
      RAGRUSS_CHECK(it != dirs.end(), request.subjects_dir.string() << ": no subject folder \"" << id << "\"");
      if (std::find(chosen.begin(), chosen.end(), *it) == chosen.end()) chosen.push_back(*it);
    }
    std::sort(chosen.begin(), chosen.end());
    dirs = chosen;
  }
  std::vector<std::string> ids;
  for (const auto& d : dirs) ids.push_back(d.filename().string());

  RunManifest manifest("evaluate", request.out_dir, request.seed);
  YAML::Node resolved = config::to_yaml(o);
  manifest.write_config(resolved);
  for (const auto& d : dirs) manifest.add_input(d);
  for (const auto& p : request.inputs) manifest.add_input(p);
  // A finished (mode, subject) is reused only under the same options and inputs.
  std::string fingerprint_text = YAML::Dump(resolved);
  for (const auto& p : request.inputs) fingerprint_text += "\ninput: " + fs::absolute(p).string();
  fingerprint_text += "\npolicy: " + request.policy_fingerprint;
  const std::string fingerprint = sha256_hex(fingerprint_text);

  auto result_path = [&](const std::string& mode, const std::string& id) {
    return request.out_dir / mode / id / "result.json";
  };
  auto finished = [&](const std::string& mode, const std::string& id) {
    const fs::path p = result_path(mode, id);
    if (!fs::exists(p)) return false;
    try {
      const auto j = nlohmann::json::parse(read_text_file(p));
      return j.value("format", "") == kSubjectResultFormat && j.value("fingerprint", "") == fingerprint;
    } catch (const std::exception&) {
      return false;
    }
  };

  std::atomic<int> evaluated{0}, resumed{0};
  Progress progress("evaluate", dirs.size(), "subjects");
  parallel_for(dirs.size(), request.threads, [&](std::size_t i, int) {
    with_context("subject " + dirs[i].string(), [&] {
      std::vector<std::string> todo;
      for (const auto& mode : request.modes)
        if (finished(mode, ids[i]))
          ++resumed;
        else
          todo.push_back(mode);
      if (todo.empty()) return;
      const volume::Subject subject = volume::load_subject(dirs[i], wf);
      const demo::StageRegions regions = demo::StageRegions::from_annotation(subject.annotation, wf);
      for (const auto& mode : todo) {
        with_context("mode " + mode, [&] {
          PolicyContext ctx;
          ctx.workflow = &wf;
          ctx.subject = &subject;
          ctx.regions = &regions;
          ctx.probe = &o.probe;
          ctx.subject_index = i;
          ctx.seed = request.seed;
          const Policy policy = request.factory(mode, ctx);
          const LoopResult r = run_closed_loop(subject, wf, o, policy);
          nlohmann::json s = score(r, wf, o.metrics);
          const fs::path dir = request.out_dir / mode / ids[i];
          fs::create_directories(dir);
          write_file_atomic(dir / "steps.jsonl", steps_jsonl(r, wf));
          write_png(dir / "trajectory.png", r, regions, wf, o, mode);
          if (request.save_frames) write_frames(dir / "frames", r, o.probe);
          s["format"] = kSubjectResultFormat;
          s["format_version"] = kResultFormatVersion;
          s["fingerprint"] = fingerprint;
          s["subject"] = r.subject;
          s["mode"] = mode;
          write_file_atomic(dir / "result.json", s.dump(2) + "\n");
          ++evaluated;
        });
      }
    });
    progress.tick();
  });
  progress.finish();

  // The table, in sorted subject order whatever the thread count.
  nlohmann::json table;
  table["format"] = kResultFormat;
  table["format_version"] = kResultFormatVersion;
  table["columns"] = columns;
  table["subjects"] = ids;
  table["mode_order"] = request.modes;  // "modes" below is keyed (and sorted) by name
  table["modes"] = nlohmann::json::object();
  for (const auto& mode : request.modes) {
    nlohmann::json m, subjects = nlohmann::json::object(), per_stage = nlohmann::json::object();
    std::vector<double> latencies;
    long steps = 0, invalid = 0, failures = 0;
    for (const auto& c : columns) per_stage[c] = 0.0;
    for (const auto& id : ids) {
      nlohmann::json r = nlohmann::json::parse(read_text_file(result_path(mode, id)));
      for (const auto& c : columns)
        per_stage[c] = per_stage[c].get<double>() + r["per_stage"][c].get<double>() / ids.size();
      for (const auto& x : r["latencies_ms"]) latencies.push_back(x.get<double>());
      steps += r["steps"].get<long>();
      invalid += r["invalid_answers"].get<long>();
      failures += r["outcome"].get<std::string>() != "stop";
      for (const char* k : {"latencies_ms", "format", "format_version", "fingerprint", "mode", "subject"}) r.erase(k);
      subjects[id] = r;
      manifest.add_output(request.out_dir / mode / id);
    }
    double avg = 0.0;
    for (const auto& c : columns) avg += per_stage[c].get<double>() / columns.size();
    m["per_stage"] = per_stage;
    m["average"] = avg;
    m["steps"] = steps;
    m["invalid_answers"] = invalid;
    m["failures"] = failures;
    m["latency_ms"] = {{"median", percentile_of(latencies, 50.0)}, {"p95", percentile_of(latencies, 95.0)}};
    m["subjects"] = subjects;
    table["modes"][mode] = m;
  }
  write_file_atomic(request.out_dir / "closed_loop.json", table.dump(2) + "\n");
  write_file_atomic(request.out_dir / "closed_loop.md",
                    markdown(table, columns, have_reference ? &reference : nullptr, request.modes, o.metrics));
  manifest.add_output(request.out_dir / "closed_loop.json");
  manifest.add_output(request.out_dir / "closed_loop.md");
  auto& info = manifest.info();
  info["modes"] = request.modes;
  info["subjects"] = ids;
  info["evaluated"] = evaluated.load();
  info["resumed"] = resumed.load();
  for (const auto& mode : request.modes) info["average"][mode] = table["modes"][mode]["average"];
  manifest.finish();

  EvaluateSummary summary;
  summary.table = table;
  summary.subjects = static_cast<int>(ids.size());
  summary.evaluated = evaluated.load();
  summary.resumed = resumed.load();
  RAGRUSS_LOG(info, "evaluate: " << summary.subjects << " subjects x " << request.modes.size() << " modes ("
                                 << summary.resumed << " resumed) -> " << request.out_dir.string());
  return summary;
}

}  // namespace ragruss::eval
