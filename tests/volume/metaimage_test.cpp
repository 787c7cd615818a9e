#include <gtest/gtest.h>

#include <fstream>

#include "ragruss/core/fileio.h"
#include "ragruss/volume/io.h"
#include "support/test_support.h"
#include "volume_test_util.h"

namespace fs = std::filesystem;

namespace ragruss::volume {
namespace {

using testing::expect_error;
using testing::pattern_volume;
using testing::rotated_geometry;

struct RoundTripCase {
  PixelType type;
  const char* ext;
  bool compress;
};

class MetaImageRoundTrip : public ::testing::TestWithParam<RoundTripCase> {};

template <class T>
void round_trip(const RoundTripCase& c) {
  test::TempDir dir;
  const Volume<T> v = pattern_volume<T>(rotated_geometry(7, 5, 3));
  const fs::path path = dir / (std::string("v") + c.ext);
  WriteOptions opt;
  opt.compress = c.compress;
  write_volume(path, v, opt);
  const AnyVolume back = read_volume(path);
  EXPECT_EQ(back.type, c.type);
  EXPECT_TRUE(back.geometry.same_grid(v.geometry, 1e-12));
  const Volume<T> typed = back.as<T>();
  EXPECT_EQ(typed.voxels, v.voxels);
  const std::string header = read_text_file(path).substr(0, 600);
  EXPECT_NE(header.find(c.compress ? "CompressedData = True" : "CompressedData = False"), std::string::npos);
  if (std::string(c.ext) == ".mhd") {
    const std::string data_name = c.compress ? "v.zraw" : "v.raw";
    EXPECT_TRUE(fs::exists(dir / data_name));
    EXPECT_NE(header.find("ElementDataFile = " + data_name), std::string::npos) << header;
  } else {
    EXPECT_NE(header.find("ElementDataFile = LOCAL"), std::string::npos);
  }
  // Nothing but the outputs is left in the folder (the writes went through temporaries).
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir.path())) files += e.is_regular_file();
  EXPECT_EQ(files, std::string(c.ext) == ".mhd" ? 2 : 1);
}

TEST_P(MetaImageRoundTrip, VoxelsAndGeometrySurvive) {
  const RoundTripCase c = GetParam();
  switch (c.type) {
    case PixelType::u8:
      return round_trip<std::uint8_t>(c);
    case PixelType::i16:
      return round_trip<std::int16_t>(c);
    case PixelType::u16:
      return round_trip<std::uint16_t>(c);
    case PixelType::f32:
      return round_trip<float>(c);
  }
}

std::vector<RoundTripCase> all_cases() {
  std::vector<RoundTripCase> out;
  for (PixelType t : {PixelType::u8, PixelType::i16, PixelType::u16, PixelType::f32})
    for (const char* ext : {".mha", ".mhd"})
      for (bool z : {false, true}) out.push_back({t, ext, z});
  return out;
}

INSTANTIATE_TEST_SUITE_P(AllTypes, MetaImageRoundTrip, ::testing::ValuesIn(all_cases()),
                         [](const ::testing::TestParamInfo<RoundTripCase>& info) {
                           return std::string(pixel_type_name(info.param.type)) + "_" + (info.param.ext + 1) +
                                  (info.param.compress ? "_zlib" : "_raw");
                         });

TEST(MetaImage, TransformMatrixRowIsDirectionOfIndexAxis) {
  test::TempDir dir;
  Geometry g;
  g.size = {2, 2, 2};
  // Index axis i runs along world +y, j along world -x, k along +z.
  g.direction << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  write_volume(dir / "r.mha", VolumeU8(g, 1));
  const std::string text = read_text_file(dir / "r.mha");
  EXPECT_NE(text.find("TransformMatrix = 0 1 0 -1 0 0 0 0 1\n"), std::string::npos) << text;
  const AnyVolume back = read_volume(dir / "r.mha");
  EXPECT_TRUE(back.geometry.direction.isApprox(g.direction));
  EXPECT_NEAR((back.geometry.index_to_world(Eigen::Vector3d(1, 0, 0)) - Eigen::Vector3d(0, 1, 0)).norm(), 0, 1e-12);
}

// A header as ITK writes it, with keys ragruss ignores, big-endian data and optional keys absent.
TEST(MetaImage, ReadsHandWrittenHeaders) {
  test::TempDir dir;
  std::string header =
      "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = True\nCompressedData = False\n"
      "Offset = 1 2 3\nCenterOfRotation = 0 0 0\nAnatomicalOrientation = RAI\nElementSpacing = 0.5 0.5 2\n"
      "DimSize = 2 1 1\nElementType = MET_SHORT\nElementDataFile = LOCAL\n";
  const unsigned char data[] = {0x01, 0x02, 0xff, 0xfe};  // big-endian 258, -2
  test::write_text(dir / "a.mha", header + std::string(reinterpret_cast<const char*>(data), 4));
  const auto v = read_volume(dir / "a.mha").as<std::int16_t>();
  EXPECT_EQ(v.voxels, (std::vector<std::int16_t>{258, -2}));
  EXPECT_EQ(v.geometry.origin_mm, Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(v.geometry.spacing_mm, Eigen::Vector3d(0.5, 0.5, 2));
  EXPECT_EQ(v.geometry.direction, Eigen::Matrix3d::Identity());

  // CRLF line ends and a detached file with HeaderSize.
  test::write_text(
      dir / "b.mhd",
      "NDims = 3\r\nDimSize = 2 2 1\r\nElementType = MET_UCHAR\r\nHeaderSize = 3\r\nElementDataFile = b.dat\r\n");
  test::write_text(dir / "b.dat", "xyz\x01\x02\x03\x04");
  EXPECT_EQ(read_volume(dir / "b.mhd").as<std::uint8_t>().voxels, (std::vector<std::uint8_t>{1, 2, 3, 4}));
}

TEST(MetaImage, Conversions) {
  const auto i16 = pattern_volume<std::int16_t>(rotated_geometry(4, 3, 2));
  const AnyVolume any = AnyVolume::from(i16);
  const VolumeF32 f = any.to_f32();
  for (std::size_t n = 0; n < f.voxels.size(); ++n) EXPECT_EQ(f.voxels[n], float(i16.voxels[n]));
  expect_error([&] { any.to_u8(); }, {"uint8", "without loss"});
  expect_error([&] { any.as<float>(); }, {"expected a float32 volume, got int16"});
  Volume<std::uint16_t> small(rotated_geometry(2, 2, 2), 200);
  EXPECT_EQ(AnyVolume::from(small).to_u8().voxels, std::vector<std::uint8_t>(8, 200));
  VolumeF32 half(rotated_geometry(2, 2, 2), 0.5f);
  expect_error([&] { AnyVolume::from(half).to_u8(); }, {"0.5"});
}

TEST(MetaImage, WriteRejectsBadVolumes) {
  test::TempDir dir;
  VolumeU8 v(rotated_geometry(2, 2, 2));
  v.voxels.pop_back();
  expect_error([&] { write_volume(dir / "x.mha", v); }, {"x.mha", "7 voxels"});
  VolumeU8 w(rotated_geometry(2, 2, 2));
  w.geometry.spacing_mm[0] = -1;
  expect_error([&] { write_volume(dir / "x.mha", w); }, {"x.mha", "spacing"});
  expect_error([&] { write_volume(dir / "x.png", VolumeU8(rotated_geometry(2, 2, 2))); },
               {"x.png", "unknown volume format"});
  expect_error([&] { write_volume(dir / "x.nrrd", VolumeU8(rotated_geometry(2, 2, 2))); }, {"read-only"});
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

// ---- bad input: one clear error each, naming the file and the key ---------------------------
class BadMetaImage : public ::testing::Test {
 protected:
  std::string header(const std::string& replace_key = "", const std::string& value = "") const {
    const std::vector<std::pair<std::string, std::string>> keys = {
        {"ObjectType", "Image"},     {"NDims", "3"},
        {"BinaryData", "True"},      {"BinaryDataByteOrderMSB", "False"},
        {"CompressedData", "False"}, {"TransformMatrix", "1 0 0 0 1 0 0 0 1"},
        {"Offset", "0 0 0"},         {"ElementSpacing", "1 1 1"},
        {"DimSize", "4 3 2"},        {"ElementType", "MET_UCHAR"},
        {"ElementDataFile", "LOCAL"}};
    std::string out;
    for (const auto& [k, v] : keys) {
      if (k == replace_key) {
        if (value != "<drop>") out += k + " = " + value + "\n";
      } else {
        out += k + " = " + v + "\n";
      }
    }
    return out;
  }
  fs::path write(const std::string& text) const {
    const fs::path p = dir_ / "bad.mha";
    test::write_text(p, text);
    return p;
  }
  void expect_bad(const std::string& text, std::initializer_list<std::string> parts) const {
    const fs::path p = write(text);
    expect_error([&] { read_volume(p); }, parts);
  }
  std::string data(std::size_t n) const { return std::string(n, '\x07'); }
  test::TempDir dir_;
};

TEST_F(BadMetaImage, Good) {
  const auto v = read_volume(write(header() + data(24))).to_u8();
  EXPECT_EQ(v.voxels, std::vector<std::uint8_t>(24, 7));
}
TEST_F(BadMetaImage, TruncatedData) { expect_bad(header() + data(23), {"bad.mha", "truncated data", "24 bytes"}); }
TEST_F(BadMetaImage, SizeMismatch) { expect_bad(header() + data(25), {"bad.mha", "header/data size mismatch"}); }
TEST_F(BadMetaImage, UnknownElementType) {
  expect_bad(header("ElementType", "MET_BANANA") + data(24),
             {"bad.mha", "ElementType", "unknown element type \"MET_BANANA\""});
  expect_bad(header("ElementType", "MET_DOUBLE") + data(192),
             {"bad.mha", "ElementType", "unsupported element type MET_DOUBLE"});
}
TEST_F(BadMetaImage, NDimsOtherThanThree) {
  expect_bad(header("NDims", "2") + data(24), {"bad.mha", "NDims", "3-D"});
  expect_bad(header("NDims", "three") + data(24), {"bad.mha", "NDims", "integer"});
}
TEST_F(BadMetaImage, NonPositiveSpacing) {
  expect_bad(header("ElementSpacing", "1 0 1") + data(24), {"bad.mha", "ElementSpacing", "positive"});
  expect_bad(header("ElementSpacing", "1 -2 1") + data(24), {"bad.mha", "ElementSpacing", "positive"});
}
TEST_F(BadMetaImage, NonOrthonormalDirection) {
  expect_bad(header("TransformMatrix", "1 0 0 0 2 0 0 0 1") + data(24), {"bad.mha", "TransformMatrix", "orthonormal"});
  expect_bad(header("TransformMatrix", "1 0 0 1 0 0 0 0 1") + data(24), {"bad.mha", "TransformMatrix", "orthonormal"});
}
TEST_F(BadMetaImage, MissingRequiredKeys) {
  expect_bad(header("DimSize", "<drop>") + data(24), {"bad.mha", "DimSize", "required key is missing"});
  expect_bad(header("ElementType", "<drop>") + data(24), {"bad.mha", "ElementType", "required key is missing"});
  expect_bad(header("NDims", "<drop>") + data(24), {"bad.mha", "NDims", "required key is missing"});
  expect_bad(header("ElementDataFile", "<drop>") + data(24), {"bad.mha", "ElementDataFile", "missing"});
}
TEST_F(BadMetaImage, GarbageValues) {
  expect_bad(header("DimSize", "4 x 2") + data(24), {"bad.mha", "DimSize", "\"4 x 2\""});
  expect_bad(header("DimSize", "4 3") + data(24), {"bad.mha", "DimSize"});
  expect_bad(header("DimSize", "4 0 2") + data(24), {"bad.mha", "DimSize", "positive"});
  expect_bad(header("Offset", "0 nan 0") + data(24), {"bad.mha", "Offset"});
  expect_bad(header("Offset", "0 0") + data(24), {"bad.mha", "Offset", "3 numbers"});
  expect_bad(header("CompressedData", "Maybe") + data(24), {"bad.mha", "CompressedData", "True or False"});
  expect_bad(header("ObjectType", "Mesh") + data(24), {"bad.mha", "ObjectType"});
  expect_bad(header("Offset", "0 0 0\nOrigin = 1 1 1") + data(24), {"bad.mha", "Origin", "disagrees with Offset"});
  EXPECT_NO_THROW(
      read_volume(write(header("Offset", "0 0 0\nPosition = 0  0 0\nElementByteOrderMSB = False") + data(24))));
  expect_bad("this is not a header\n" + header() + data(24), {"bad.mha", "line 1"});
  expect_bad(header("DimSize", "100000 100000 10") + data(24), {"bad.mha", "truncated data"});
  expect_bad(header("DimSize", "4000000000 1 1") + data(24), {"bad.mha", "DimSize", "out of range"});
}
TEST_F(BadMetaImage, MissingDetachedDataFile) {
  expect_bad(header("ElementDataFile", "nowhere.raw"), {"bad.mha", "ElementDataFile", "nowhere.raw", "not found"});
}
TEST_F(BadMetaImage, CorruptZlibStream) {
  const auto packed_good = [] {
    Geometry g;
    g.size = {4, 3, 2};
    test::TempDir d;
    WriteOptions o;
    o.compress = true;
    write_volume(d / "z.mha", VolumeU8(g, 7), o);
    const std::string text = read_text_file(d / "z.mha");
    return text.substr(text.find("ElementDataFile = LOCAL\n") + 24);
  }();
  auto zheader = [&](std::size_t n) {
    return header("CompressedData", "True\nCompressedDataSize = " + std::to_string(n));
  };
  EXPECT_EQ(read_volume(write(zheader(packed_good.size()) + packed_good)).to_u8().voxels,
            std::vector<std::uint8_t>(24, 7));
  std::string flipped = packed_good;
  flipped[2] = static_cast<char>(flipped[2] ^ 0x5a);
  flipped[3] = static_cast<char>(flipped[3] ^ 0xff);
  expect_bad(zheader(flipped.size()) + flipped, {"bad.mha", "CompressedData", "zlib"});
  expect_bad(zheader(9) + std::string(9, '\x42'), {"bad.mha", "CompressedData", "corrupt zlib stream"});
  const std::string cut = packed_good.substr(0, packed_good.size() - 4);
  expect_bad(zheader(cut.size()) + cut, {"bad.mha", "truncated zlib stream"});
  expect_bad(zheader(packed_good.size() + 10) + packed_good, {"bad.mha", "truncated data", "CompressedDataSize"});
  expect_bad(zheader(0) + packed_good, {"bad.mha", "CompressedDataSize", "positive"});
  // A tiny stream cannot declare a huge volume (checked before allocating).
  std::string huge = zheader(9);
  huge.replace(huge.find("DimSize = 4 3 2"), 15, "DimSize = 9000 9000 900");
  expect_bad(huge + std::string(9, '\x42'), {"bad.mha", "cannot hold"});
}
TEST_F(BadMetaImage, MissingFileAndUnknownExtension) {
  expect_error([&] { read_volume(dir_ / "absent.mha"); }, {"absent.mha", "not found"});
  test::write_text(dir_ / "v.tiff", "x");
  expect_error([&] { read_volume(dir_ / "v.tiff"); }, {"v.tiff", "unknown volume format"});
}

}  // namespace
}  // namespace ragruss::volume
