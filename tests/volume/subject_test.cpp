#include "ragruss/volume/subject.h"

#include <gtest/gtest.h>

#include "ragruss/core/fileio.h"
#include "ragruss/volume/io.h"
#include "ragruss/workflow/workflow.h"
#include "support/test_support.h"
#include "volume_test_util.h"

namespace fs = std::filesystem;

namespace ragruss::volume {
namespace {

using testing::expect_error;

const workflow::Workflow& carotid() {
  static const workflow::Workflow wf = workflow::Workflow::load(test::source_dir() / "configs/workflow/carotid.yaml");
  return wf;
}

// The volume spans x, y in [0, 9] mm and z in [50, 68] mm.
Geometry subject_grid() {
  Geometry g;
  g.size = {10, 10, 10};
  g.spacing_mm = Eigen::Vector3d(1, 1, 2);
  g.origin_mm = Eigen::Vector3d(0, 0, 50);
  return g;
}

Annotation good_annotation() {
  Annotation a;
  a.subject = "vol_000";
  a.labels = {{"lumen", 1}, {"thyroid", 5}, {"vein", 2}};
  // Written in reverse workflow order: loading must reorder them.
  for (int s = carotid().stage_count(); s >= 1; --s) {
    Waypoint w;
    w.stage = carotid().stage(s).name;
    w.position_mm = {4.5, 0.0, 50.0 + 2.0 * s};
    w.rotation_deg = s >= 7 ? 90.0 : 0.0;
    a.waypoints.push_back(w);
  }
  a.centreline = {{4.5, 5, 51}, {4.5, 5, 60}};
  return a;
}

fs::path make_subject(const fs::path& dir, const Annotation& a = good_annotation()) {
  fs::create_directories(dir);
  VolumeU8 image(subject_grid(), 100);
  image.at(1, 2, 3) = 7;
  VolumeU8 labels(subject_grid(), 0);
  labels.at(4, 4, 4) = 1;
  write_volume(dir / "volume.mha", image);
  write_volume(dir / "labels.mha", labels);
  write_annotation(dir / "annotation.yaml", a);
  return dir;
}

TEST(Subject, LoadsAndReordersWaypoints) {
  test::TempDir tmp;
  const fs::path dir = make_subject(tmp / "subj");
  const Subject s = load_subject(dir, carotid());
  EXPECT_EQ(s.annotation.subject, "vol_000");
  EXPECT_EQ(s.image.at(1, 2, 3), 7);
  EXPECT_EQ(s.labels.at(4, 4, 4), 1);
  EXPECT_TRUE(s.image.geometry.same_grid(s.labels.geometry));
  ASSERT_EQ(s.annotation.waypoints.size(), 8u);
  for (int n = 1; n <= 8; ++n) {
    EXPECT_EQ(s.waypoint(n).stage, carotid().stage(n).name);
    EXPECT_DOUBLE_EQ(s.waypoint(n).position_mm[2], 50.0 + 2.0 * n);
  }
  EXPECT_DOUBLE_EQ(s.waypoint(8).rotation_deg, 90.0);
  EXPECT_EQ(s.label_id("thyroid"), 5);
  expect_error([&] { s.label_id("heart"); }, {"heart", "lumen, thyroid, vein"});
  expect_error([&] { s.waypoint(9); }, {"stage 9"});
  EXPECT_EQ(s.annotation.centreline.size(), 2u);
}

TEST(Subject, AnnotationRoundTripIsHumanReadable) {
  test::TempDir tmp;
  Annotation original = good_annotation();
  original.waypoints[0].position_mm = {1.0 / 3.0, 0.1 + 0.2, 50.0 + 1e-9};  // full precision survives
  write_annotation(tmp / "a.yaml", original);
  const std::string text = read_text_file(tmp / "a.yaml");
  EXPECT_NE(text.find("format: ragruss.annotation"), std::string::npos) << text;
  EXPECT_NE(text.find("{stage: Examine CCA proximal, position_mm: [4.5, 0, 52]"), std::string::npos) << text;
  const Annotation a = read_annotation(tmp / "a.yaml", carotid());
  EXPECT_EQ(a.labels, good_annotation().labels);
  EXPECT_EQ(a.waypoints.front().stage, "Examine CCA proximal");  // workflow order
  EXPECT_EQ(a.centreline, good_annotation().centreline);
  EXPECT_EQ(a.waypoints.back().position_mm, original.waypoints[0].position_mm);
  EXPECT_EQ(a.waypoints.back().stage, "Longitudinal scan completed");
}

class BadSubject : public ::testing::Test {
 protected:
  void expect_bad(const Annotation& a, std::initializer_list<std::string> parts) {
    const fs::path dir = make_subject(tmp_ / ("s" + std::to_string(counter_++)), a);
    expect_error([&] { load_subject(dir, carotid()); }, parts);
  }
  void expect_bad_text(const std::string& yaml, std::initializer_list<std::string> parts) {
    const fs::path dir = make_subject(tmp_ / ("s" + std::to_string(counter_++)));
    test::write_text(dir / "annotation.yaml", yaml);
    expect_error([&] { load_subject(dir, carotid()); }, parts);
    expect_error([&] { read_annotation(dir / "annotation.yaml", carotid()); }, parts);
  }
  test::TempDir tmp_;
  int counter_ = 0;
};

TEST_F(BadSubject, WaypointOutsideTheVolume) {
  Annotation a = good_annotation();
  // File index 4 is stage 4 (written in reverse order).
  a.waypoints[4].position_mm = {4.5, 0.0, 70.0};
  expect_bad(a, {"annotation.yaml: waypoints[4].position_mm: waypoint of stage \"Transverse scan completed\" lies "
                 "outside the volume"});
  a = good_annotation();
  a.waypoints[0].position_mm = {-0.5, 0.0, 60.0};
  expect_bad(a, {"waypoints[0].position_mm", "Longitudinal scan completed", "outside the volume"});
}

TEST_F(BadSubject, UnknownStageListsTheKnownOnes) {
  Annotation a = good_annotation();
  a.waypoints[2].stage = "Examine the heart";
  expect_bad(a, {"annotation.yaml: waypoints[2].stage: unknown stage \"Examine the heart\"", "1 Examine CCA proximal",
                 "Longitudinal scan completed"});
}

TEST_F(BadSubject, StagesNeedExactlyOneWaypoint) {
  Annotation a = good_annotation();
  a.waypoints.erase(a.waypoints.begin() + 3);  // stage 5
  expect_bad(a, {"annotation.yaml: waypoints: stage 5 \"Return to carotid bulb\" has no waypoint"});
  a = good_annotation();
  a.waypoints.push_back(a.waypoints[1]);
  expect_bad(a, {"waypoints[8].stage", "already has a waypoint (waypoints[1])"});
}

TEST_F(BadSubject, LabelsMustNameLumenAndThyroid) {
  Annotation a = good_annotation();
  a.labels.erase("thyroid");
  expect_bad(a, {"annotation.yaml: labels", "\"thyroid\" is required"});
  a = good_annotation();
  a.labels["lumen"] = 300;
  expect_bad(a, {"labels.lumen: id 300 is out of range [0, 255]"});
  a.labels["lumen"] = -1;
  expect_bad(a, {"labels.lumen", "out of range"});
}

TEST_F(BadSubject, FormatAndKeys) {
  expect_bad_text("format: ragruss.workflow\nformat_version: 1\n",
                  {"annotation.yaml: format", "ragruss.annotation", "annotation.yaml?"});
  expect_bad_text("subject: a\n", {"annotation.yaml: format: required value is missing"});
  expect_bad_text("format: ragruss.annotation\nformat_version: 2\nsubject: a\n",
                  {"annotation.yaml: format_version: version 2 is not supported", "ragruss phantom"});
  expect_bad_text(
      "format: ragruss.annotation\nformat_version: 1\nsubject: a\nlabels: {lumen: 1, thyroid: 2}\nwaypoints: "
      "[]\ncolour: red\n",
      {"annotation.yaml", "colour"});
  expect_bad_text(
      "format: ragruss.annotation\nformat_version: 1\nsubject: a\nlabels: {lumen: 1, thyroid: 2}\n"
      "waypoints:\n  - {stage: Examine CCA proximal, position_mm: [1, 2]}\n",
      {"annotation.yaml: waypoints[0].position_mm", "3 values"});
  expect_bad_text(
      "format: ragruss.annotation\nformat_version: 1\nsubject: a\nlabels: {lumen: one, thyroid: 2}\nwaypoints: []\n",
      {"annotation.yaml: labels.lumen", "integer"});
  expect_bad_text(
      "format: ragruss.annotation\nformat_version: 1\nsubject: a\nworkflow: thyroid\nlabels: {lumen: 1, thyroid: "
      "2}\nwaypoints: []\n",
      {"annotation.yaml: workflow", "\"thyroid\""});
  expect_bad_text("format: [unclosed\n", {"annotation.yaml", "malformed YAML"});
}

TEST_F(BadSubject, VolumesPresentAndOnTheSameGrid) {
  const fs::path dir = make_subject(tmp_ / "missing");
  fs::remove(dir / "labels.mha");
  expect_error([&] { load_subject(dir, carotid()); }, {"labels.mha", "file not found"});
  const fs::path dir2 = make_subject(tmp_ / "grid");
  Geometry g = subject_grid();
  g.spacing_mm[0] = 1.1;
  write_volume(dir2 / "labels.mha", VolumeU8(g));
  expect_error([&] { load_subject(dir2, carotid()); }, {"labels.mha", "grid differs from volume.mha"});
  Geometry h = subject_grid();
  h.size[2] = 11;
  write_volume(dir2 / "labels.mha", VolumeU8(h));
  expect_error([&] { load_subject(dir2, carotid()); }, {"labels.mha", "10x10x11 vs 10x10x10"});
  // Labels must be uint8 ids (a float volume with fractions cannot be).
  write_volume(dir2 / "labels.mha", VolumeF32(subject_grid(), 0.5f));
  expect_error([&] { load_subject(dir2, carotid()); }, {"labels.mha", "uint8"});
  expect_error([&] { load_subject(tmp_ / "nothing", carotid()); }, {"nothing", "not found"});
  test::write_text(dir2 / "volume.mha", "NDims = 3\n");
  expect_error([&] { load_subject(dir2, carotid()); }, {"volume.mha", "required key is missing"});
}

TEST(Subject, ListSubjects) {
  test::TempDir tmp;
  make_subject(tmp / "vol_002");
  make_subject(tmp / "vol_000");
  fs::create_directories(tmp / "not_a_subject");
  test::write_text(tmp / "notes.txt", "x");
  const auto subjects = list_subjects(tmp.path());
  ASSERT_EQ(subjects.size(), 2u);
  EXPECT_EQ(subjects[0].filename(), "vol_000");
  EXPECT_EQ(subjects[1].filename(), "vol_002");
  expect_error([&] { list_subjects(tmp / "absent"); }, {"absent", "not found"});
}

}  // namespace
}  // namespace ragruss::volume
