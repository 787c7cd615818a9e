#include "ragruss/volume/subject.h"

#include <algorithm>
#include <cmath>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/volume/io.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::volume {

using config::between;
using config::required;

template <class V>
void Waypoint::fields(V& v) {
  v("stage", stage, required);
  v("position_mm", position_mm, required);
  v("rotation_deg", rotation_deg, between(0.0, 180.0));
}

template <class V>
void Annotation::fields(V& v) {
  v("format", format);
  v("format_version", format_version);
  v("subject", subject, required);
  v("workflow", workflow);
  v("labels", labels, required);
  v("waypoints", waypoints, required);
  v("centreline", centreline);
}

int Subject::label_id(const std::string& structure) const {
  auto it = annotation.labels.find(structure);
  if (it == annotation.labels.end()) {
    std::string known;
    for (const auto& [name, id] : annotation.labels) known += (known.empty() ? "" : ", ") + name;
    RAGRUSS_FAIL((dir / "annotation.yaml").string()
                 << ": labels: no id for structure \"" << structure << "\" (named: " << known << ")");
  }
  return it->second;
}

const Waypoint& Subject::waypoint(int stage_number) const {
  RAGRUSS_CHECK(stage_number >= 1 && stage_number <= static_cast<int>(annotation.waypoints.size()),
                "subject " << annotation.subject << ": no waypoint for stage " << stage_number << " (it has "
                           << annotation.waypoints.size() << ")");
  return annotation.waypoints[stage_number - 1];
}

namespace {

constexpr const char* kRequiredLabels[] = {"lumen", "thyroid"};

// The annotation in file order (so messages can name waypoints[i] as written), fully validated
// except for the volume-dependent checks.
Annotation parse_annotation(const fs::path& file, const workflow::Workflow& wf) {
  const config::Document doc = config::load_file(file);
  const std::string where = file.string();
  // Format first, so that a different kind of YAML file gets a hint instead of "unknown key" errors.
  {
    const YAML::Node fmt = doc.root["format"];
    RAGRUSS_CHECK(fmt.IsDefined() && fmt.IsScalar(),
                  where << ": format: required value is missing (expected format: " << kAnnotationFormat
                        << "; is this a subject's annotation.yaml?)");
    RAGRUSS_CHECK(fmt.Scalar() == kAnnotationFormat, where << ": format: expected \"" << kAnnotationFormat
                                                           << "\", got \"" << fmt.Scalar()
                                                           << "\" (is this a subject's annotation.yaml?)");
    const YAML::Node ver = doc.root["format_version"];
    RAGRUSS_CHECK(ver.IsDefined() && ver.IsScalar(),
                  where << ": format_version: required value is missing (expected " << kAnnotationFormatVersion << ")");
    RAGRUSS_CHECK(ver.Scalar() == std::to_string(kAnnotationFormatVersion),
                  where << ": format_version: version " << ver.Scalar()
                        << " is not supported (this ragruss reads version " << kAnnotationFormatVersion
                        << "); regenerate the subject with `ragruss phantom` or convert the annotation");
  }
  Annotation a;
  config::read(doc, a);
  RAGRUSS_CHECK(!a.subject.empty(), where << ": subject: must not be empty");
  RAGRUSS_CHECK(a.workflow == wf.spec().name, where << ": workflow: the annotation is for workflow \"" << a.workflow
                                                    << "\", the loaded workflow is \"" << wf.spec().name << "\"");
  for (const auto& [name, id] : a.labels)
    RAGRUSS_CHECK(id >= 0 && id <= 255, where << ": labels." << name << ": id " << id << " is out of range [0, 255]");
  for (const char* name : kRequiredLabels)
    RAGRUSS_CHECK(a.labels.count(name),
                  where << ": labels: the id of \"" << name << "\" is required (labels must name lumen and thyroid)");
  std::vector<int> seen(wf.stage_count() + 1, -1);
  for (std::size_t i = 0; i < a.waypoints.size(); ++i) {
    const Waypoint& w = a.waypoints[i];
    const std::string key = "waypoints[" + std::to_string(i) + "]";
    const int number = wf.find_stage(w.stage);
    RAGRUSS_CHECK(number > 0, where << ": " << key << ".stage: unknown stage \"" << w.stage
                                    << "\" (known stages: " << wf.stage_list() << ")");
    RAGRUSS_CHECK(seen[number] < 0, where << ": " << key << ".stage: stage \"" << w.stage
                                          << "\" already has a waypoint (waypoints[" << seen[number] << "])");
    seen[number] = static_cast<int>(i);
    for (int c = 0; c < 3; ++c)
      RAGRUSS_CHECK(std::isfinite(w.position_mm[c]),
                    where << ": " << key << ".position_mm[" << c << "]: must be finite");
  }
  for (int s = 1; s <= wf.stage_count(); ++s)
    RAGRUSS_CHECK(seen[s] >= 0, where << ": waypoints: stage " << s << " \"" << wf.stage(s).name
                                      << "\" has no waypoint (every workflow stage needs exactly one)");
  for (std::size_t i = 0; i < a.centreline.size(); ++i)
    for (int c = 0; c < 3; ++c)
      RAGRUSS_CHECK(std::isfinite(a.centreline[i][c]),
                    where << ": centreline[" << i << "][" << c << "]: must be finite");
  return a;
}

void reorder_waypoints(Annotation& a, const workflow::Workflow& wf) {
  std::stable_sort(a.waypoints.begin(), a.waypoints.end(), [&](const Waypoint& x, const Waypoint& y) {
    return wf.find_stage(x.stage) < wf.find_stage(y.stage);
  });
}

}  // namespace

Annotation read_annotation(const fs::path& file, const workflow::Workflow& wf) {
  Annotation a = parse_annotation(file, wf);
  reorder_waypoints(a, wf);
  return a;
}

void write_annotation(const fs::path& file, const Annotation& annotation) {
  YAML::Node root = config::to_yaml(annotation);
  // Flow style keeps one waypoint per line, as a person writes it by hand.
  for (YAML::Node w : root["waypoints"]) {
    w["position_mm"].SetStyle(YAML::EmitterStyle::Flow);
    w.SetStyle(YAML::EmitterStyle::Flow);
  }
  root["labels"].SetStyle(YAML::EmitterStyle::Flow);
  for (YAML::Node p : root["centreline"]) p.SetStyle(YAML::EmitterStyle::Flow);
  if (annotation.centreline.empty()) root.remove("centreline");
  config::write_yaml(file, root);
}

Subject load_subject(const fs::path& dir, const workflow::Workflow& wf) {
  std::error_code ec;
  RAGRUSS_CHECK_FOUND(fs::is_directory(dir, ec), dir.string() << ": subject folder not found");
  Subject s;
  s.dir = dir;
  const fs::path annotation_file = dir / "annotation.yaml";
  const fs::path volume_file = dir / "volume.mha";
  const fs::path labels_file = dir / "labels.mha";
  for (const fs::path& p : {annotation_file, volume_file, labels_file})
    RAGRUSS_CHECK_FOUND(
        fs::exists(p, ec),
        p.string() << ": file not found (a subject folder holds volume.mha, labels.mha and annotation.yaml)");
  s.annotation = parse_annotation(annotation_file, wf);
  s.image = read_volume_u8(volume_file);
  s.labels = read_volume_u8(labels_file);
  const Geometry& gi = s.image.geometry;
  const Geometry& gl = s.labels.geometry;
  if (!gl.same_grid(gi, 1e-5)) {
    RAGRUSS_FAIL(labels_file.string() << ": grid differs from volume.mha (size " << gl.size[0] << "x" << gl.size[1]
                                      << "x" << gl.size[2] << " vs " << gi.size[0] << "x" << gi.size[1] << "x"
                                      << gi.size[2] << ", spacing " << gl.spacing_mm.transpose() << " vs "
                                      << gi.spacing_mm.transpose() << ", origin " << gl.origin_mm.transpose() << " vs "
                                      << gi.origin_mm.transpose() << ")");
  }
  for (std::size_t i = 0; i < s.annotation.waypoints.size(); ++i) {
    const Waypoint& w = s.annotation.waypoints[i];
    const Eigen::Vector3d p(w.position_mm[0], w.position_mm[1], w.position_mm[2]);
    RAGRUSS_CHECK(gi.contains_world(p),
                  annotation_file.string()
                      << ": waypoints[" << i << "].position_mm: waypoint of stage \"" << w.stage
                      << "\" lies outside the volume (" << p.transpose() << " mm; the volume spans "
                      << gi.index_to_world(Eigen::Vector3d::Zero()).transpose() << " to "
                      << gi.index_to_world(Eigen::Vector3d(gi.size[0] - 1, gi.size[1] - 1, gi.size[2] - 1)).transpose()
                      << " mm)");
  }
  reorder_waypoints(s.annotation, wf);
  return s;
}

std::vector<fs::path> list_subjects(const fs::path& root) {
  std::error_code ec;
  RAGRUSS_CHECK_FOUND(fs::is_directory(root, ec), root.string() << ": subjects folder not found");
  std::vector<fs::path> out;
  fs::directory_iterator it(root, ec);
  RAGRUSS_CHECK(!ec, root.string() << ": cannot list: " << ec.message());
  for (const auto& e : it)
    if (e.is_directory(ec) && fs::exists(e.path() / "annotation.yaml", ec)) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace ragruss::volume
