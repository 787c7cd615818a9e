#include "ragruss/workflow/workflow.h"

#include <gtest/gtest.h>

#include "ragruss/core/error.h"
#include "support/test_support.h"

namespace ragruss::workflow {
namespace {

TEST(Workflow, CarotidTableMatchesTheDesign) {
  const Workflow w = Workflow::load(test::source_dir() / "configs/workflow/carotid.yaml");
  ASSERT_EQ(w.stage_count(), 8);
  EXPECT_EQ(w.stage(1).name, "Examine CCA proximal");
  EXPECT_EQ(w.stage(1).explanation, "Thyroid is near the CCA");
  EXPECT_EQ(w.stage(4).next_api, "tracking backward");
  EXPECT_EQ(w.stage(6).next_api, "rotation clockwise");
  EXPECT_EQ(w.stage(8).next_api, "stop");
  EXPECT_EQ(w.stage_number("Return completed"), 6);
  EXPECT_EQ(w.embedding(0), std::vector<float>(16, 0.0f));
  EXPECT_EQ(w.embedding(3), std::vector<float>(16, 0.4f));
  EXPECT_EQ(w.api("tracking backward").first_step_mm, 2.0);
  EXPECT_EQ(w.api("tracking backward").step_mm, 1.5);
  EXPECT_EQ(w.api("rotation clockwise").max_deg, 90.0);
}

TEST(Workflow, UnknownStageIsAClearError) {
  const Workflow w = Workflow::load_default();
  try {
    w.stage_number("Examine the heart");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("unknown stage \"Examine the heart\""), std::string::npos);
  }
}

TEST(Workflow, BadFilesNameTheKey) {
  test::TempDir dir;
  test::write_text(dir / "w.yaml",
                   "name: x\napis:\n  - {name: go, motion: translate}\nstages:\n  - {name: a, explanation: b, "
                   "next_api: fly, phase: forward}\n");
  try {
    Workflow::load(dir / "w.yaml");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("stages[0].next_api: unknown API \"fly\""), std::string::npos) << e.what();
  }
  test::write_text(dir / "v.yaml", "name: x\napis: []\nstages: []\nextra: 1\n");
  EXPECT_THROW(Workflow::load(dir / "v.yaml"), Error);
}

}  // namespace
}  // namespace ragruss::workflow
