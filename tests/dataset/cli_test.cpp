// `ragruss demos` and `ragruss dataset` through the binary: outputs, and one-line errors.
#include <gtest/gtest.h>

#include <filesystem>

#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss::test {
namespace {

int lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

TEST(DemosDatasetCli, EndToEndAndOneLineErrors) {
  TempDir dir;
  const std::string p = (dir / "p").string(), d = (dir / "d").string(), s = (dir / "s").string();
  auto r = run_ragruss("phantom --preset fast --subjects 3 --seed 2 -q --out " + p);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_ragruss("demos --subjects " + p + " --out " + d + " -q --set expert.short_scans.count=3 --seed 4");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(fs::exists(dir / "d/vol_002/frames.h5"));
  EXPECT_TRUE(fs::exists(dir / "d/vol_002/trajectory.png"));
  EXPECT_TRUE(fs::exists(dir / "d/manifest.json"));
  r = run_ragruss("dataset --demos " + d + " --out " + s + " -q --set split.train_count=2 --set split.test_count=1" +
                  " --export-llava " + (dir / "l").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* f :
       {"s/frames.h5", "s/a.h5", "s/c_train.jsonl", "s/manifest.json", "l/c_train.json", "l/frames/000000.png"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  // Bad input: exit code 1 and one line naming the problem.
  r = run_ragruss("dataset --demos " + d + " --out " + (dir / "bad").string() +
                  " -q --set split.test_subjects=[vol_999]");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(lines(r.output), 1) << r.output;
  EXPECT_NE(r.output.find("unknown subject \"vol_999\""), std::string::npos) << r.output;
  r = run_ragruss("dataset --demos " + d + " --out " + (dir / "bad").string() + " -q --set window_frames=400 " +
                  "--set split.train_count=2 --set split.test_count=1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(lines(r.output), 1) << r.output;
  EXPECT_NE(r.output.find("shorter than the window"), std::string::npos) << r.output;
  fs::create_directories(dir / "empty");
  r = run_ragruss("demos --subjects " + (dir / "empty").string() + " --out " + (dir / "bad2").string() + " -q");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(lines(r.output), 1) << r.output;
  EXPECT_NE(r.output.find("no subject folders"), std::string::npos) << r.output;
  r = run_ragruss("demos --subjects " + p + " --out " + (dir / "bad3").string() + " -q --set expert.bogus=1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("expert.bogus"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace ragruss::test
