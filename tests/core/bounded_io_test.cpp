// Size bounds on outside text: a file or a line that is too large is refused before it is buffered.
#include "ragruss/core/bounded_io.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "ragruss/core/config.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss {
namespace {

// A sparse file of `bytes` zero bytes: gigabytes on disk cost nothing.
void make_sparse(const fs::path& p, std::uintmax_t bytes) {
  { std::ofstream(p, std::ios::binary); }
  fs::resize_file(p, bytes);
}

TEST(BoundedIo, ReadsAFileUnderTheBound) {
  test::TempDir tmp;
  test::write_text(tmp / "a.yaml", "a: 1\n");
  EXPECT_EQ(read_text_file_bounded(tmp / "a.yaml"), "a: 1\n");
  EXPECT_EQ(read_text_file_bounded(tmp / "a.yaml", 5), "a: 1\n");
  EXPECT_NE(
      test::error_of([&] { read_text_file_bounded(tmp / "a.yaml", 4); }).find("5 bytes, more than the 4-byte limit"),
      std::string::npos);
  EXPECT_NE(test::error_of([&] { read_text_file_bounded(tmp / "missing.yaml"); }).find("missing.yaml: no such file"),
            std::string::npos);
}

TEST(BoundedIo, RefusesAGigabyteConfigBeforeReadingIt) {
  test::TempDir tmp;
  const fs::path p = tmp / "huge.yaml";
  make_sparse(p, std::uintmax_t{1} << 30);
  const std::string e = test::error_of([&] { config::load_file(p); });
  EXPECT_NE(e.find("huge.yaml: 1073741824 bytes, more than the 67108864-byte limit"), std::string::npos) << e;
}

TEST(BoundedIo, ReadsLines) {
  std::istringstream in("one\n\ntwo\r\nlast");
  std::string line;
  std::vector<std::string> lines;
  while (read_line_bounded(in, line, "t")) lines.push_back(line);
  EXPECT_EQ(lines, (std::vector<std::string>{"one", "", "two\r", "last"}));
  std::istringstream empty("");
  EXPECT_FALSE(read_line_bounded(empty, line, "t"));
  std::istringstream ends_with_newline("x\n");
  EXPECT_TRUE(read_line_bounded(ends_with_newline, line, "t"));
  EXPECT_FALSE(read_line_bounded(ends_with_newline, line, "t"));
}

TEST(BoundedIo, RefusesAGigabyteLine) {
  test::TempDir tmp;
  const fs::path p = tmp / "huge.jsonl";
  make_sparse(p, std::uintmax_t{1} << 30);  // one line of 2^30 NUL bytes, no newline
  std::ifstream in(p, std::ios::binary);
  std::string line;
  const std::string e = test::error_of([&] { read_line_bounded(in, line, "huge.jsonl:1"); });
  EXPECT_NE(e.find("huge.jsonl:1: line longer than 16777216 bytes"), std::string::npos) << e;
  EXPECT_LE(line.size(), kMaxJsonLineBytes);
  std::istringstream small("abcdef\nxy\n");
  EXPECT_NE(test::error_of([&] { read_line_bounded(small, line, "s", 5); }).find("s: line longer than 5 bytes"),
            std::string::npos);
}

}  // namespace
}  // namespace ragruss
