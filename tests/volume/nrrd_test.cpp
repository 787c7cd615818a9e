#include <gtest/gtest.h>
#include <zlib.h>

#include <cstring>

#include "ragruss/volume/io.h"
#include "support/test_support.h"
#include "volume_test_util.h"

namespace fs = std::filesystem;

namespace ragruss::volume {
namespace {

using testing::expect_error;

std::string gzip(const std::string& raw) {
  z_stream zs;
  std::memset(&zs, 0, sizeof(zs));
  EXPECT_EQ(deflateInit2(&zs, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY), Z_OK);
  std::string out(deflateBound(&zs, raw.size()) + 64, '\0');
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(raw.data()));
  zs.avail_in = static_cast<uInt>(raw.size());
  zs.next_out = reinterpret_cast<Bytef*>(out.data());
  zs.avail_out = static_cast<uInt>(out.size());
  EXPECT_EQ(deflate(&zs, Z_FINISH), Z_STREAM_END);
  out.resize(zs.total_out);
  deflateEnd(&zs);
  return out;
}

// int16 values 0, -1, 2, -3, ... in the byte order asked for.
std::string short_data(int n, bool big_endian) {
  std::string out;
  for (int v = 0; v < n; ++v) {
    const std::int16_t x = static_cast<std::int16_t>(v % 2 ? -v : v);
    const auto u = static_cast<std::uint16_t>(x);
    const char lo = static_cast<char>(u & 0xff), hi = static_cast<char>(u >> 8);
    out += big_endian ? std::string{hi, lo} : std::string{lo, hi};
  }
  return out;
}

std::string header(const std::string& encoding, const std::string& endian, const std::string& extra = "") {
  return "NRRD0004\n"
         "# Complete NRRD file format specification at: http://teem.sourceforge.net/nrrd/format.html\n"
         "type: short\n"
         "dimension: 3\n"
         "space: left-posterior-superior\n"
         "sizes: 4 3 2\n"
         "space directions: (0,0.5,0) (-0.7,0,0) (0,0,2)\n"
         "kinds: domain domain domain\n"
         "endian: " +
         endian +
         "\n"
         "encoding: " +
         encoding +
         "\n"
         "space origin: (1.5,-2,30)\n"
         "Segment0_Name:=lumen\n" +
         extra;
}

void expect_geometry_and_voxels(const AnyVolume& v) {
  ASSERT_EQ(v.type, PixelType::i16);
  EXPECT_EQ(v.geometry.size, (std::array<int, 3>{4, 3, 2}));
  EXPECT_NEAR((v.geometry.spacing_mm - Eigen::Vector3d(0.5, 0.7, 2)).norm(), 0, 1e-12);
  EXPECT_NEAR((v.geometry.origin_mm - Eigen::Vector3d(1.5, -2, 30)).norm(), 0, 1e-12);
  Eigen::Matrix3d d;
  d << 0, -1, 0, 1, 0, 0, 0, 0, 1;  // columns: index axis directions
  EXPECT_NEAR((v.geometry.direction - d).norm(), 0, 1e-12);
  const auto typed = v.as<std::int16_t>();
  for (int n = 0; n < 24; ++n) EXPECT_EQ(typed.voxels[n], n % 2 ? -n : n);
  EXPECT_NEAR((v.geometry.index_to_world(Eigen::Vector3d(1, 1, 1)) - Eigen::Vector3d(1.5 - 0.7, -2 + 0.5, 32)).norm(),
              0, 1e-12);
}

TEST(Nrrd, AttachedRawAndGzip) {
  test::TempDir dir;
  test::write_text(dir / "raw.nrrd", header("raw", "little") + "\n" + short_data(24, false));
  expect_geometry_and_voxels(read_volume(dir / "raw.nrrd"));
  test::write_text(dir / "big.nrrd", header("raw", "big") + "\n" + short_data(24, true));
  expect_geometry_and_voxels(read_volume(dir / "big.nrrd"));
  test::write_text(dir / "gz.nrrd", header("gzip", "little") + "\n" + gzip(short_data(24, false)));
  expect_geometry_and_voxels(read_volume(dir / "gz.nrrd"));
}

TEST(Nrrd, DetachedRawAndGzip) {
  test::TempDir dir;
  test::write_text(dir / "raw.nhdr", header("raw", "little", "data file: raw.raw\n"));
  test::write_text(dir / "raw.raw", short_data(24, false));
  expect_geometry_and_voxels(read_volume(dir / "raw.nhdr"));
  test::write_text(dir / "gz.nhdr", header("gz", "little", "data file: gz.raw.gz\n"));
  test::write_text(dir / "gz.raw.gz", gzip(short_data(24, false)));
  expect_geometry_and_voxels(read_volume(dir / "gz.nhdr"));
  // byte skip past a preamble in the data file.
  test::write_text(dir / "skip.nhdr", header("raw", "little", "data file: skip.raw\nbyte skip: 5\n"));
  test::write_text(dir / "skip.raw", "HELLO" + short_data(24, false));
  expect_geometry_and_voxels(read_volume(dir / "skip.nhdr"));
}

TEST(Nrrd, SpacingsWithoutSpaceAndOtherTypes) {
  test::TempDir dir;
  test::write_text(
      dir / "u8.nrrd",
      "NRRD0001\ntype: uchar\ndimension: 3\nsizes: 2 2 1\nspacings: 0.3 0.3 1\nencoding: raw\n\n\x01\x02\x03\x04");
  const auto v = read_volume(dir / "u8.nrrd").to_u8();
  EXPECT_EQ(v.voxels, (std::vector<std::uint8_t>{1, 2, 3, 4}));
  EXPECT_EQ(v.geometry.spacing_mm, Eigen::Vector3d(0.3, 0.3, 1));
  float f[2] = {1.5f, -2.25f};
  test::write_text(dir / "f.nrrd",
                   "NRRD0005\ntype: float\ndimension: 3\nsizes: 2 1 1\nendian: little\nencoding: raw\n\n" +
                       std::string(reinterpret_cast<const char*>(f), 8));
  EXPECT_EQ(read_volume(dir / "f.nrrd").to_f32().voxels, (std::vector<float>{1.5f, -2.25f}));
}

TEST(Nrrd, BadInput) {
  test::TempDir dir;
  auto bad = [&](const std::string& name, const std::string& text, std::initializer_list<std::string> parts) {
    test::write_text(dir / name, text);
    expect_error([&] { read_volume(dir / name); }, parts);
  };
  const std::string data = short_data(24, false);
  bad("magic.nrrd", "NRRX0004\n", {"magic.nrrd", "not a NRRD file"});
  bad("trunc.nrrd", header("raw", "little") + "\n" + data.substr(0, 40), {"trunc.nrrd", "truncated data"});
  bad("extra.nrrd", header("raw", "little") + "\n" + data + "xx", {"extra.nrrd", "header/data size mismatch"});
  std::string h = header("raw", "little");
  bad("dim.nrrd", std::string(h).replace(h.find("dimension: 3"), 12, "dimension: 2") + "\n" + data,
      {"dim.nrrd", "dimension", "3-D"});
  bad("type.nrrd", std::string(h).replace(h.find("type: short"), 11, "type: double") + "\n" + data,
      {"type.nrrd", "type", "\"double\""});
  bad("enc.nrrd", header("bzip2", "little") + "\n" + data, {"enc.nrrd", "encoding", "bzip2"});
  bad("endian.nrrd", header("raw", "middle") + "\n" + data, {"endian.nrrd", "endian"});
  bad("gz.nrrd", header("gzip", "little") + "\n" + std::string(30, 'x'), {"gz.nrrd", "gzip"});
  const std::string zipped = gzip(data);
  bad("gzcut.nrrd", header("gzip", "little") + "\n" + zipped.substr(0, zipped.size() / 2),
      {"gzcut.nrrd", "truncated gzip stream"});
  bad("zero.nrrd", std::string(h).replace(h.find("(-0.7,0,0)"), 10, "(0,0,0)") + "\n" + data,
      {"zero.nrrd", "space directions", "zero length"});
  bad("skew.nrrd", std::string(h).replace(h.find("(-0.7,0,0)"), 10, "(0.7,0.7,0)") + "\n" + data,
      {"skew.nrrd", "space directions", "not orthogonal"});
  bad("garbage.nrrd", std::string(h).replace(h.find("sizes: 4 3 2"), 12, "sizes: 4 3 z") + "\n" + data,
      {"garbage.nrrd", "sizes"});
  bad("nosizes.nrrd", std::string(h).replace(h.find("sizes: 4 3 2\n"), 13, "") + "\n" + data,
      {"nosizes.nrrd", "sizes", "missing"});
  bad("missing.nhdr", header("raw", "little", "data file: absent.raw\n"),
      {"missing.nhdr", "data file", "absent.raw", "not found"});
  bad("nodata.nhdr", header("raw", "little"), {"nodata.nhdr", "data file"});
  bad("origin.nrrd", std::string(h).replace(h.find("(1.5,-2,30)"), 11, "(1.5,-2)") + "\n" + data,
      {"origin.nrrd", "space origin"});
}

}  // namespace
}  // namespace ragruss::volume
