#pragma once
// Subject folders: volume.mha (B-mode, uint8), labels.mha (uint8 ids, same grid) and annotation.yaml.
// Real users write the annotation by hand; `ragruss phantom` writes it from the generated geometry.
//
// annotation.yaml:
//   format: ragruss.annotation
//   format_version: 1
//   subject: vol_000
//   workflow: carotid
//   labels: {lumen: 1, thyroid: 5, ...}     # structure name -> id in labels.mha; lumen and thyroid required
//   waypoints:                              # exactly one per workflow stage, in world mm
//     - {stage: Examine CCA proximal, position_mm: [x, y, z], rotation_deg: 0}
//   centreline: [[x, y, z], ...]            # optional: CCA then ICA, caudal to cranial, world mm
#include <array>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "ragruss/volume/volume.h"

namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::volume {

inline constexpr const char* kAnnotationFormat = "ragruss.annotation";
inline constexpr int kAnnotationFormatVersion = 1;

struct Waypoint {
  std::string stage;                           // exact stage text from the workflow
  std::array<double, 3> position_mm{0, 0, 0};  // world mm: probe footprint centre on the skin
  double rotation_deg = 0.0;                   // probe rotation about its depth axis, degrees, [0, 180]
  template <class V>
  void fields(V& v);
};

struct Annotation {
  std::string format = kAnnotationFormat;
  int format_version = kAnnotationFormatVersion;
  std::string subject;                            // subject id
  std::string workflow = "carotid";               // workflow name
  std::map<std::string, int> labels;              // structure -> label id, [0, 255]
  std::vector<Waypoint> waypoints;                // one per stage
  std::vector<std::array<double, 3>> centreline;  // optional, world mm
  template <class V>
  void fields(V& v);
};

struct Subject {
  std::filesystem::path dir;
  Annotation annotation;
  VolumeU8 image;   // B-mode
  VolumeU8 labels;  // label ids, same grid as image

  int label_id(const std::string& structure) const;  // throws Error when the annotation lacks it
  // The waypoint of workflow stage `stage_number` (1-based, in workflow order).
  const Waypoint& waypoint(int stage_number) const;
};

// Reads and validates the annotation only (names the file and key on error).
Annotation read_annotation(const std::filesystem::path& file, const workflow::Workflow& wf);
void write_annotation(const std::filesystem::path& file, const Annotation& annotation);

// Loads a subject folder and validates it: both volumes present and on the same grid, every
// workflow stage has exactly one waypoint (unknown stages rejected), every waypoint inside the
// volume, required label ids named. Waypoints are reordered into workflow order.
Subject load_subject(const std::filesystem::path& dir, const workflow::Workflow& wf);

// Subject folders under `root` (sorted by name): every child folder holding an annotation.yaml.
std::vector<std::filesystem::path> list_subjects(const std::filesystem::path& root);

}  // namespace ragruss::volume
