// The HDF5 layer (lib/h5): typed reads that name the file and dataset, raw chunk copies.
#include "ragruss/h5/h5.h"

#include <gtest/gtest.h>

#include <algorithm>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "support/test_support.h"

namespace ragruss::h5 {
namespace {

TEST(H5, ErrorsNameFileAndDataset) {
  test::TempDir dir;
  {
    File f = File::create(dir / "x.h5");
    f.write<std::int32_t>("v", {3}, {1, 2, 3});
    f.close();
  }
  File f = File::open(dir / "x.h5");
  try {
    f.read<double>("v");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("x.h5: v: expected float64, stored as int32"), std::string::npos) << e.what();
  }
  EXPECT_THROW(f.read<std::int32_t>("missing/thing"), Error);
  EXPECT_THROW(f.require_format("ragruss.demo_frames", 1), Error);
  EXPECT_THROW(File::open(dir / "none.h5"), Error);
  test::write_text(dir / "text.h5", "not hdf5");
  EXPECT_THROW(File::open(dir / "text.h5"), Error);
}

TEST(H5, RawChunkCopy) {
  test::TempDir dir;
  std::vector<std::uint8_t> data(4 * 6 * 5);
  for (std::size_t i = 0; i < data.size(); ++i) data[i] = static_cast<std::uint8_t>(i);
  {
    File f = File::create(dir / "src.h5");
    DatasetOptions o;
    o.chunk = {1, 6, 5};
    o.deflate_level = 3;
    f.write("images", {4, 6, 5}, data, o);
  }
  File src = File::open(dir / "src.h5");
  Dataset s = src.open_dataset("images");
  EXPECT_TRUE(s.one_row_chunks());
  EXPECT_TRUE(s.deflate_only());
  {
    File dst = File::create(dir / "dst.h5");
    DatasetOptions o;
    o.chunk = {1, 6, 5};
    o.deflate_level = 3;
    Dataset d = dst.create_dataset("images", DType::u8, {2, 6, 5}, o);
    d.write_chunk_raw(0, s.read_chunk_raw(3));
    d.write_chunk_raw(1, s.read_chunk_raw(1));
  }
  std::vector<std::uint64_t> shape;
  const auto back = File::open(dir / "dst.h5").read<std::uint8_t>("images", &shape);
  ASSERT_EQ(shape, (std::vector<std::uint64_t>{2, 6, 5}));
  EXPECT_TRUE(std::equal(back.begin(), back.begin() + 30, data.begin() + 90));
  EXPECT_TRUE(std::equal(back.begin() + 30, back.end(), data.begin() + 30));
}

}  // namespace
}  // namespace ragruss::h5
