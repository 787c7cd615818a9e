// Same seed and index => identical bytes, whatever the thread count or the number of subjects.
#include <gtest/gtest.h>

#include "fixture.h"
#include "ragruss/core/fileio.h"
#include "ragruss/phantom/phantom.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss::phantom {
namespace {

using test::fast_options;
using test::fast_subjects;
using test::kSeed;

TEST(PhantomDeterminism, SameSeedAndIndexGiveIdenticalVolumes) {
  const GeneratedSubject& a = fast_subjects()[2];
  GenerateOptions two_threads;
  two_threads.threads = 2;
  const GeneratedSubject b = generate_subject(fast_options(), kSeed, 2, two_threads);
  EXPECT_TRUE(a.image.voxels == b.image.voxels);
  EXPECT_TRUE(a.labels.voxels == b.labels.voxels);
  EXPECT_TRUE(a.image.geometry.same_grid(b.image.geometry, 0.0));
  ASSERT_EQ(a.annotation.waypoints.size(), b.annotation.waypoints.size());
  for (std::size_t s = 0; s < a.annotation.waypoints.size(); ++s)
    EXPECT_EQ(a.annotation.waypoints[s].position_mm, b.annotation.waypoints[s].position_mm);
  // Another index or seed is another volunteer.
  EXPECT_FALSE(a.image.voxels == fast_subjects()[3].image.voxels);
  const GeneratedSubject c = generate_subject(fast_options(), kSeed + 1, 2);
  EXPECT_NE(c.parameters.flow_divider_z_mm, a.parameters.flow_divider_z_mm);
}

TEST(PhantomDeterminism, LabelsAloneMatchTheGeneratedLabels) {
  const GeneratedSubject& s = fast_subjects()[1];
  EXPECT_TRUE(rasterise_labels(fast_options(), s.parameters, kSeed, 1, 2).voxels == s.labels.voxels);
}

TEST(PhantomDeterminism, SubjectOfARunEqualsTheSubjectAlone) {
  ragruss::test::TempDir dir;
  PhantomOptions o = fast_options();
  o.output.previews = false;
  PhantomRequest r;
  r.out = dir / "run";
  r.subjects = 4;
  r.seed = kSeed;
  r.threads = 2;
  r.preset = "fast";
  const nlohmann::json manifest = run_phantom(o, r);
  EXPECT_EQ(manifest["info"]["subjects"], 4);
  write_subject(dir / "alone", generate_subject(o, kSeed, 3), o);
  for (const char* f : {"volume.mha", "labels.mha", "annotation.yaml"})
    EXPECT_EQ(sha256_file(dir / "run" / "vol_003" / f), sha256_file(dir / "alone" / f)) << f;
  // The run folder is a valid subject set.
  const workflow::Workflow wf = workflow::Workflow::load_default();
  const auto subjects = volume::list_subjects(dir / "run");
  ASSERT_EQ(subjects.size(), 4u);
  const volume::Subject loaded = volume::load_subject(subjects[3], wf);
  EXPECT_EQ(loaded.annotation.subject, "vol_003");
  EXPECT_EQ(loaded.label_id("lumen"), kLumen);
  EXPECT_EQ(loaded.label_id("thyroid"), kThyroid);
  EXPECT_FALSE(loaded.annotation.centreline.empty());
  EXPECT_TRUE(fs::exists(dir / "run" / "subjects.csv"));
  EXPECT_TRUE(fs::exists(dir / "run" / "config.yaml"));
  EXPECT_TRUE(fs::exists(dir / "run" / "manifest.json"));
}

TEST(PhantomDeterminism, ParameterTableHasOneRowPerSubject) {
  std::vector<SubjectSummary> rows;
  for (const auto& s : fast_subjects()) rows.push_back(summarize(s));
  const std::string csv = parameters_csv(rows);
  std::size_t lines = 0;
  for (char c : csv) lines += c == '\n';
  EXPECT_EQ(lines, rows.size() + 1);
  EXPECT_EQ(csv.rfind("subject,flow_divider_z_mm,", 0), 0u);
  EXPECT_NE(csv.find("stage8_z_mm"), std::string::npos);
  EXPECT_NE(csv.find("\nvol_005,"), std::string::npos);
}

}  // namespace
}  // namespace ragruss::phantom
