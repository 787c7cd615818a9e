// The `ragruss demos` step: every subject's demonstrations, plots, summary and manifest.
#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/parallel.h"
#include "ragruss/core/progress.h"
#include "ragruss/core/resources.h"
#include "ragruss/demo/expert.h"
#include "ragruss/demo/palette.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::demo {

namespace {

// Distinct BGR colours for up to 10 stages (tab10), cycled beyond.
cv::Scalar stage_color(int stage) {  // BGR
  const auto c = stage_rgb(stage);
  return cv::Scalar(c[2], c[1], c[0]);
}

std::string csv_quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) out += (c == '"') ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

}  // namespace

void write_trajectory_png(const fs::path& path, const SubjectFrames& sf, const StageRegions& regions, int width_px,
                          int height_px) {
  const int legend_w = 250, left = 60, top = 30, bottom = 40;
  cv::Mat img(height_px, width_px + legend_w, CV_8UC3, cv::Scalar(255, 255, 255));
  const int plot_w = width_px - left - 20, plot_h = height_px - top - bottom;
  int max_step = 1;
  double lo = 1e300, hi = -1e300;
  for (const auto& s : sf.scans) max_step = std::max(max_step, s.offset_steps + s.frame_count - 1);
  for (const auto& f : sf.frames) {
    const double z = regions.position_mm(Eigen::Vector3d(f.position_mm[0], f.position_mm[1], f.position_mm[2]));
    lo = std::min(lo, z);
    hi = std::max(hi, z);
  }
  for (double z : regions.start_mm) {
    lo = std::min(lo, z);
    hi = std::max(hi, z);
  }
  if (!(hi > lo)) hi = lo + 1.0;
  const double pad = 0.05 * (hi - lo);
  lo -= pad;
  hi += pad;
  auto px = [&](double step, double z) {
    return cv::Point(left + static_cast<int>(std::lround(step / max_step * plot_w)),
                     top + plot_h - static_cast<int>(std::lround((z - lo) / (hi - lo) * plot_h)));
  };
  // Axes, stage waypoints as dashed-looking thin lines.
  cv::rectangle(img, cv::Point(left, top), cv::Point(left + plot_w, top + plot_h), cv::Scalar(0, 0, 0), 1);
  for (int s = 1; s <= regions.stage_count(); ++s) {
    const cv::Point a = px(0, regions.start_mm[s - 1]), b = px(max_step, regions.start_mm[s - 1]);
    for (int x = a.x; x < b.x; x += 8)
      cv::line(img, cv::Point(x, a.y), cv::Point(std::min(x + 4, b.x), a.y), stage_color(s), 1);
  }
  const int ticks = 5;
  for (int t = 0; t <= ticks; ++t) {
    const double z = lo + (hi - lo) * t / ticks;
    std::ostringstream os;
    os.precision(0);
    os << std::fixed << z;
    cv::putText(img, os.str(), cv::Point(5, px(0, z).y + 4), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
    const int st = static_cast<int>(std::lround(static_cast<double>(max_step) * t / ticks));
    cv::putText(img, std::to_string(st), cv::Point(px(st, lo).x - 8, top + plot_h + 15), cv::FONT_HERSHEY_SIMPLEX, 0.4,
                cv::Scalar(0, 0, 0), 1);
  }
  cv::putText(img, "step", cv::Point(left + plot_w / 2, height_px - 8), cv::FONT_HERSHEY_SIMPLEX, 0.45,
              cv::Scalar(0, 0, 0), 1);
  cv::putText(img, sf.subject + ": position along the vessel (mm) vs step", cv::Point(left, 20),
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  // Scans: grey polylines, dots coloured by stage (complete scans large, short scans small).
  for (const auto& s : sf.scans) {
    std::vector<cv::Point> pts;
    for (int k = 0; k < s.frame_count; ++k) {
      const auto& f = sf.frames[s.first_frame + k];
      pts.push_back(px(s.offset_steps + k,
                       regions.position_mm(Eigen::Vector3d(f.position_mm[0], f.position_mm[1], f.position_mm[2]))));
    }
    cv::polylines(img, pts, false, cv::Scalar(200, 200, 200), 1, cv::LINE_AA);
    for (int k = 0; k < s.frame_count; ++k)
      cv::circle(img, pts[k], s.kind == "complete" ? 3 : 2, stage_color(sf.frames[s.first_frame + k].stage), cv::FILLED,
                 cv::LINE_AA);
  }
  const auto counts = sf.stage_counts();
  for (int s = 1; s <= static_cast<int>(sf.stage_names.size()); ++s) {
    const cv::Point p(width_px + 5, top + 8 + (s - 1) * 22);
    cv::circle(img, p, 5, stage_color(s), cv::FILLED, cv::LINE_AA);
    cv::putText(img, std::to_string(s) + " " + sf.stage_names[s - 1] + " (" + std::to_string(counts[s - 1]) + ")",
                p + cv::Point(10, 4), cv::FONT_HERSHEY_SIMPLEX, 0.35, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  std::vector<std::uint8_t> png;
  RAGRUSS_CHECK(cv::imencode(".png", img, png), path.string() << ": PNG encoding failed");
  write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(png.data()), png.size()));
}

DemosSummary run_demos(const DemosRequest& request) {
  const fs::path& subjects_dir = request.subjects_dir;
  const fs::path& out_dir = request.out_dir;
  const DemosOptions& options = request.options;
  const std::uint64_t seed = request.seed;
  const int threads = request.threads;
  const workflow::Workflow wf = workflow::Workflow::load(resolve_path(options.workflow));
  RAGRUSS_CHECK_FOUND(fs::is_directory(subjects_dir), subjects_dir.string() << ": subjects folder not found");
  const std::vector<fs::path> dirs = volume::list_subjects(subjects_dir);
  RAGRUSS_CHECK(!dirs.empty(), subjects_dir.string() << ": no subject folders (folders holding annotation.yaml)");

  RunManifest manifest("demos", out_dir, seed);
  manifest.write_config(config::to_yaml(options));
  manifest.add_input(subjects_dir);

  const int stages = wf.stage_count();
  std::vector<std::string> names(dirs.size());
  std::vector<std::vector<int>> counts(dirs.size());
  std::vector<int> scans(dirs.size()), frames(dirs.size());
  Progress progress("demos", dirs.size(), "subjects");
  parallel_for(dirs.size(), threads, [&](std::size_t i, int) {
    with_context("subject " + dirs[i].string(), [&] {
      const volume::Subject subject = volume::load_subject(dirs[i], wf);
      const SubjectFrames sf = make_subject_demos(subject, wf, options.probe, options.expert, seed, i);
      const fs::path dir = out_dir / subject.annotation.subject;
      fs::create_directories(dir);
      FramesWriteOptions w;
      w.deflate_level = options.deflate_level;
      write_subject_frames(dir / "frames.h5", sf, w);
      write_trajectory_png(dir / "trajectory.png", sf, StageRegions::from_annotation(subject.annotation, wf),
                           options.plot_width_px, options.plot_height_px);
      names[i] = sf.subject;
      counts[i] = sf.stage_counts();
      scans[i] = static_cast<int>(sf.scans.size());
      frames[i] = static_cast<int>(sf.frames.size());
    });
    progress.tick();
  });
  progress.finish();
  for (std::size_t i = 1; i < names.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      RAGRUSS_CHECK(names[i] != names[j], "subjects " << dirs[j].string() << " and " << dirs[i].string()
                                                      << " have the same subject id \"" << names[i] << "\"");

  DemosSummary summary;
  summary.subjects = static_cast<int>(dirs.size());
  summary.stage_counts.assign(stages, 0);
  std::ostringstream csv;
  csv << "subject,scans,frames";
  for (int s = 1; s <= stages; ++s) csv << "," << csv_quote(wf.stage(s).name);
  csv << "\n";
  nlohmann::json per_subject = nlohmann::json::object();
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    csv << csv_quote(names[i]) << "," << scans[i] << "," << frames[i];
    nlohmann::json sc = nlohmann::json::object();
    for (int s = 1; s <= stages; ++s) {
      csv << "," << counts[i][s - 1];
      summary.stage_counts[s - 1] += counts[i][s - 1];
      sc[wf.stage(s).name] = counts[i][s - 1];
    }
    csv << "\n";
    summary.frames += frames[i];
    summary.scans += scans[i];
    per_subject[names[i]] = {{"scans", scans[i]}, {"frames", frames[i]}, {"stage_counts", sc}};
    manifest.add_output(out_dir / names[i]);
  }
  write_file_atomic(out_dir / "summary.csv", csv.str());
  manifest.add_output(out_dir / "summary.csv");
  nlohmann::json totals = nlohmann::json::object();
  for (int s = 1; s <= stages; ++s) totals[wf.stage(s).name] = summary.stage_counts[s - 1];
  auto& info = manifest.info();
  info["subjects"] = summary.subjects;
  info["scans"] = summary.scans;
  info["frames"] = summary.frames;
  info["stage_counts"] = totals;
  info["per_subject"] = per_subject;
  info["frames_format"] = kFramesFormat;
  info["frames_format_version"] = kFramesFormatVersion;
  manifest.finish();
  RAGRUSS_LOG(info, "demos: " << summary.subjects << " subjects, " << summary.scans << " scans, " << summary.frames
                              << " frames -> " << out_dir.string());
  return summary;
}

}  // namespace ragruss::demo
