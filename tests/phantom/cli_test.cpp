// `ragruss phantom` end to end, and its errors: one line, non-zero exit.
#include <gtest/gtest.h>

#include "ragruss/core/fileio.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss::phantom {
namespace {

using ragruss::test::run_ragruss;
using ragruss::test::TempDir;

int lines_of(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

TEST(PhantomCli, WritesSubjectFoldersTableConfigAndManifest) {
  TempDir dir;
  const auto r = run_ragruss("phantom --out '" + (dir / "a").string() + "' --subjects 2 --seed 11 --preset fast -q");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* sub : {"vol_000", "vol_001"}) {
    for (const char* f : {"volume.mha", "labels.mha", "annotation.yaml"}) EXPECT_TRUE(fs::exists(dir / "a" / sub / f));
    for (int s = 1; s <= 8; ++s)
      EXPECT_TRUE(fs::exists(dir / "a" / sub / "preview" / ("stage_" + std::to_string(s) + ".png"))) << s;
  }
  EXPECT_TRUE(fs::exists(dir / "a" / "config.yaml"));
  EXPECT_TRUE(fs::exists(dir / "a" / "manifest.json"));
  EXPECT_EQ(lines_of(read_text_file(dir / "a" / "subjects.csv")), 3);
  const std::string mha = read_text_file(dir / "a" / "vol_000" / "volume.mha");
  EXPECT_NE(mha.find("CompressedData = True"), std::string::npos);
  // Reproducible: the same command gives the same volumes.
  const auto again =
      run_ragruss("phantom --out '" + (dir / "b").string() + "' --subjects 1 --seed 11 --preset fast -q");
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_EQ(sha256_file(dir / "a" / "vol_000" / "volume.mha"), sha256_file(dir / "b" / "vol_000" / "volume.mha"));
  EXPECT_EQ(sha256_file(dir / "a" / "vol_000" / "annotation.yaml"),
            sha256_file(dir / "b" / "vol_000" / "annotation.yaml"));
}

void expect_one_line_error(const std::string& args, const std::string& needle) {
  const auto r = run_ragruss(args);
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_EQ(lines_of(r.output), 1) << r.output;
  EXPECT_NE(r.output.find(needle), std::string::npos) << r.output;
}

TEST(PhantomCli, BadConfigsGiveOneLineNamingTheKey) {
  TempDir dir;
  const std::string out = " --out '" + (dir / "out").string() + "' --subjects 1 --preset fast -q";
  ragruss::test::write_text(dir / "neg.yaml", "vessels:\n  cca_diameter_mm: {mean: -6.3, sd: 0.5}\n");
  expect_one_line_error("phantom --config '" + (dir / "neg.yaml").string() + "'" + out, "vessels.cca_diameter_mm");
  ragruss::test::write_text(dir / "minmax.yaml", "thyroid:\n  overlap_mm: {min: 3, max: 1}\n");
  expect_one_line_error("phantom --config '" + (dir / "minmax.yaml").string() + "'" + out, "thyroid.overlap_mm");
  ragruss::test::write_text(dir / "unknown.yaml", "grid:\n  voxel_mm: 0.3\n");
  expect_one_line_error("phantom --config '" + (dir / "unknown.yaml").string() + "'" + out, "grid.voxel_mm");
  expect_one_line_error("phantom --set acoustics.tgc_compensation=2" + out, "acoustics.tgc_compensation");
  EXPECT_FALSE(fs::exists(dir / "out" / "manifest.json"));
}

TEST(PhantomCli, UnwritableOutputIsAClearError) {
  TempDir dir;
  ragruss::test::write_text(dir / "file", "x");
  expect_one_line_error("phantom --out '" + (dir / "file" / "sub").string() + "' --subjects 1 --preset fast -q",
                        "error");
}

}  // namespace
}  // namespace ragruss::phantom
