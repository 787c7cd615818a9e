#include "ragruss/core/fileio.h"

#include <gtest/gtest.h>

#include <fstream>

#include "ragruss/core/error.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss {
namespace {

TEST(AtomicWrite, WritesAndReplaces) {
  test::TempDir dir;
  write_file_atomic(dir / "a.txt", "one");
  write_file_atomic(dir / "a.txt", "two");
  EXPECT_EQ(read_text_file(dir / "a.txt"), "two");
  int files = 0;
  for (auto& e : fs::directory_iterator(dir.path())) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST(AtomicWrite, WriterThrowingMidwayLeavesNoFile) {
  test::TempDir dir;
  const fs::path target = dir / "out.bin";
  EXPECT_THROW(write_atomically(target,
                                [&](const fs::path& tmp) {
                                  std::ofstream(tmp) << "half of the data";
                                  throw Error("disk full");
                                }),
               Error);
  EXPECT_FALSE(fs::exists(target));
  EXPECT_TRUE(fs::is_empty(dir.path())) << "temporary file left behind";
}

TEST(AtomicWrite, TemporaryKeepsExtension) {
  AtomicOutput out("/tmp/some/dir/image.png");
  EXPECT_EQ(out.temp_path().extension(), ".png");
  EXPECT_EQ(out.temp_path().parent_path(), fs::path("/tmp/some/dir"));
}

TEST(FileIo, Sha256KnownVector) {
  EXPECT_EQ(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  test::TempDir dir;
  write_file_atomic(dir / "abc", "abc");
  EXPECT_EQ(sha256_file(dir / "abc"), sha256_hex("abc"));
}

TEST(FileIo, UnwritableOutputFolder) {
  test::TempDir dir;
  write_file_atomic(dir / "file", "x");
  EXPECT_THROW(ensure_output_dir(dir / "file"), Error);  // exists and is a file
  EXPECT_THROW(ensure_output_dir("/proc/ragruss_cannot_create"), Error);
}

}  // namespace
}  // namespace ragruss
