// Subject folders, the parameter table and the whole `ragruss phantom` step.
#include <algorithm>
#include <iomanip>
#include <sstream>

#include "params_fields.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/parallel.h"
#include "ragruss/core/progress.h"
#include "ragruss/phantom/phantom.h"
#include "ragruss/sim/frame_png.h"
#include "ragruss/sim/probe.h"
#include "ragruss/sim/slicer.h"
#include "ragruss/volume/io.h"

namespace fs = std::filesystem;

namespace ragruss::phantom {

namespace {

struct CsvNames {
  std::vector<std::string> names;
  template <class T>
  void operator()(const char* key, T&) {
    names.emplace_back(key);
  }
};

struct CsvValues {
  std::vector<std::string> values;
  template <class T>
  void operator()(const char*, T& value) {
    std::ostringstream os;
    if constexpr (std::is_same_v<T, bool>) {
      os << (value ? "true" : "false");
    } else {
      os << std::setprecision(10) << value;
    }
    values.push_back(os.str());
  }
};

}  // namespace

void write_subject(const fs::path& dir, const GeneratedSubject& subject, const PhantomOptions& options) {
  with_context("writing " + dir.string(), [&] {
    ensure_output_dir(dir);
    volume::WriteOptions w;
    w.compress = options.output.compress;
    w.compression_level = options.output.compression_level;
    volume::write_volume(dir / "volume.mha", subject.image, w);
    volume::write_volume(dir / "labels.mha", subject.labels, w);
    volume::write_annotation(dir / "annotation.yaml", subject.annotation);
    if (!options.output.previews) return;
    ensure_output_dir(dir / "preview");
    const sim::ProbeOptions probe;  // the default linear probe (DESIGN section 4)
    const sim::Slicer slicer(subject.image, probe);
    std::vector<std::uint8_t> frame(std::size_t(probe.rows) * probe.columns);
    for (std::size_t s = 0; s < subject.annotation.waypoints.size(); ++s) {
      const volume::Waypoint& wp = subject.annotation.waypoints[s];
      const Eigen::Vector3d p(wp.position_mm[0], wp.position_mm[1], wp.position_mm[2]);
      slicer.render(sim::probe_pose(p, wp.rotation_deg), frame.data());
      sim::write_frame_png(dir / "preview" / ("stage_" + std::to_string(s + 1) + ".png"), frame.data(), probe.rows,
                           probe.columns);
    }
  });
}

SubjectSummary summarize(const GeneratedSubject& subject) {
  return {subject.id, subject.parameters, subject.annotation.waypoints};
}

std::string parameters_csv(const std::vector<SubjectSummary>& subjects) {
  std::ostringstream os;
  CsvNames names;
  SubjectParameters().fields(names);
  os << "subject";
  for (const auto& n : names.names) os << "," << n;
  const std::size_t stages = subjects.empty() ? 0 : subjects.front().waypoints.size();
  for (std::size_t s = 0; s < stages; ++s) os << ",stage" << s + 1 << "_z_mm";
  os << "\n";
  for (const auto& sub : subjects) {
    CsvValues values;
    SubjectParameters p = sub.parameters;
    p.fields(values);
    os << sub.id;
    for (const auto& v : values.values) os << "," << v;
    for (const auto& wp : sub.waypoints) os << "," << std::setprecision(10) << wp.position_mm[2];
    os << "\n";
  }
  return os.str();
}

nlohmann::json run_phantom(const PhantomOptions& options, const PhantomRequest& request) {
  RAGRUSS_CHECK(request.subjects >= 1, "--subjects: expected at least 1, got " << request.subjects);
  options.validate();
  RunManifest manifest("phantom", request.out, request.seed);
  manifest.write_config(config::to_yaml(options));
  const int threads = request.threads <= 0 ? hardware_threads() : request.threads;
  std::vector<SubjectSummary> summaries(request.subjects);
  {
    Progress progress("phantom", request.subjects, "subjects");
    // One subject per worker (each single-threaded), or all threads inside a lone subject.
    const bool inner = request.subjects == 1;
    parallel_for(request.subjects, inner ? 1 : threads, [&](std::size_t i, int) {
      GenerateOptions g;
      g.threads = inner ? threads : 1;
      const GeneratedSubject subject = generate_subject(options, request.seed, i, g);
      write_subject(request.out / subject.id, subject, options);
      summaries[i] = summarize(subject);
      progress.tick();
    });
  }
  write_file_atomic(request.out / "subjects.csv", parameters_csv(summaries));
  for (const auto& s : summaries) manifest.add_output(request.out / s.id);
  manifest.add_output(request.out / "subjects.csv");
  manifest.info()["subjects"] = request.subjects;
  manifest.info()["preset"] = request.preset;
  manifest.info()["labels"] = nlohmann::json::object();
  for (const auto& [name, id] : label_table()) manifest.info()["labels"][name] = id;
  RAGRUSS_LOG(info, "phantom: wrote " << request.subjects << " subjects to " << request.out.string());
  return manifest.finish();
}

}  // namespace ragruss::phantom
