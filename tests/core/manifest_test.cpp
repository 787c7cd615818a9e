#include "ragruss/core/manifest.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include "ragruss/core/fileio.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss {
namespace {

// A rerun removes what a killed run of the step left under temporary names (any depth), and keeps
// everything else: other files, and temporaries of live processes (ragruss run's run_step.json).
TEST(Manifest, RerunRemovesTemporariesOfDeadProcesses) {
  test::TempDir dir;
  const fs::path out = dir / "out";
  fs::create_directories(out / "vol_000" / ".database.tmp999999998_1");
  const std::string dead = "999999999";  // above any pid_max: no such process
  const std::string live = std::to_string(::getppid());
  write_file_atomic(out / (".frames.tmp" + dead + "_1.h5"), "x");
  write_file_atomic(out / "vol_000" / (".frames.tmp" + dead + "_3.h5"), "x");
  write_file_atomic(out / "vol_000" / ".database.tmp999999998_1" / "items.h5", "x");
  write_file_atomic(out / (".run_step.tmp" + live + "_2.json"), "x");
  write_file_atomic(out / "frames.h5", "x");
  write_file_atomic(out / ".hidden", "x");
  { RunManifest m("demos", out, 0); }
  EXPECT_FALSE(fs::exists(out / (".frames.tmp" + dead + "_1.h5")));
  EXPECT_FALSE(fs::exists(out / "vol_000" / (".frames.tmp" + dead + "_3.h5")));
  EXPECT_FALSE(fs::exists(out / "vol_000" / ".database.tmp999999998_1"));
  EXPECT_TRUE(fs::exists(out / (".run_step.tmp" + live + "_2.json")));
  EXPECT_TRUE(fs::exists(out / "frames.h5"));
  EXPECT_TRUE(fs::exists(out / ".hidden"));
}

TEST(Manifest, RecordsRunFactsAndHashes) {
  test::TempDir dir;
  write_file_atomic(dir / "input.txt", "abc");
  set_process_info({{"ragruss", "phantom", "--out", "x"}, 2});
  RunManifest m("phantom", dir / "out", 17);
  YAML::Node cfg;
  cfg["subjects"] = 3;
  m.write_config(cfg);
  write_file_atomic(dir / "out" / "result.bin", "abc");
  EXPECT_FALSE(fs::exists(dir / "out" / "manifest.json")) << "manifest must only appear when the run completes";
  m.add_input(dir / "input.txt");
  m.add_output(dir / "out");
  m.info()["subjects"] = 3;
  const auto j = m.finish();
  const auto back = nlohmann::json::parse(read_text_file(dir / "out" / "manifest.json"));
  EXPECT_EQ(back, j);
  EXPECT_EQ(j["format"], "ragruss.manifest");
  EXPECT_EQ(j["step"], "phantom");
  EXPECT_EQ(j["seed"], 17);
  EXPECT_EQ(j["threads"], 2);
  EXPECT_EQ(j["command_line"][1], "phantom");
  EXPECT_TRUE(j.contains("git") && j.contains("version") && j.contains("started") && j.contains("finished"));
  const std::string abc = sha256_hex("abc");
  ASSERT_EQ(j["outputs"].size(), 2u);  // result.bin and config.yaml
  EXPECT_EQ(j["outputs"]["result.bin"], abc);
  ASSERT_EQ(j["inputs"].size(), 1u);
  EXPECT_EQ(j["inputs"].begin().value(), abc);
  EXPECT_TRUE(fs::exists(dir / "out" / "config.yaml"));
  EXPECT_NE(read_text_file(dir / "out" / "log.txt").find("phantom: writing to"), std::string::npos);
}

}  // namespace
}  // namespace ragruss
