#include <gtest/gtest.h>
#include <hdf5.h>

#include <tuple>

#include "ragruss/volume/io.h"
#include "support/test_support.h"
#include "volume_test_util.h"

namespace fs = std::filesystem;

namespace ragruss::volume {
namespace {

using testing::expect_error;
using testing::pattern_volume;
using testing::rotated_geometry;

template <class T>
void hdf5_round_trip(bool compress) {
  test::TempDir dir;
  const Volume<T> v = pattern_volume<T>(rotated_geometry(6, 4, 3));
  WriteOptions opt;
  opt.compress = compress;
  write_volume(dir / "v.h5", v, opt);
  const AnyVolume back = read_volume(dir / "v.h5");
  EXPECT_EQ(back.type, pixel_type_of<T>());
  EXPECT_TRUE(back.geometry.same_grid(v.geometry, 0.0));
  EXPECT_EQ(back.as<T>().voxels, v.voxels);
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir.path())) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST(Hdf5Volume, RoundTripEveryType) {
  for (bool z : {false, true}) {
    hdf5_round_trip<std::uint8_t>(z);
    hdf5_round_trip<std::int16_t>(z);
    hdf5_round_trip<std::uint16_t>(z);
    hdf5_round_trip<float>(z);
  }
}

TEST(Hdf5Volume, CustomDatasetPath) {
  test::TempDir dir;
  WriteOptions opt;
  opt.hdf5_dataset = "subject/labels";
  const auto v = pattern_volume<std::uint8_t>(rotated_geometry(3, 3, 3));
  write_volume(dir / "s.hdf5", v, opt);
  EXPECT_EQ(read_hdf5_volume(dir / "s.hdf5", "subject/labels").as<std::uint8_t>().voxels, v.voxels);
  expect_error([&] { read_volume(dir / "s.hdf5"); }, {"s.hdf5", "dataset \"volume\" not found"});
}

// A file written without ragruss's attributes, and one with a foreign format name.
TEST(Hdf5Volume, BadInput) {
  test::TempDir dir;
  test::write_text(dir / "text.h5", "not hdf5 at all");
  expect_error([&] { read_volume(dir / "text.h5"); }, {"text.h5", "not an HDF5 file"});
  expect_error([&] { read_volume(dir / "absent.h5"); }, {"absent.h5", "not found"});

  const fs::path bare = dir / "bare.h5";
  {
    hid_t f = H5Fcreate(bare.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    const hsize_t dims[2] = {2, 2};
    hid_t s = H5Screate_simple(2, dims, nullptr);
    hid_t d = H5Dcreate2(f, "volume", H5T_STD_U8LE, s, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    const unsigned char data[4] = {1, 2, 3, 4};
    H5Dwrite(d, H5T_NATIVE_UINT8, H5S_ALL, H5S_ALL, H5P_DEFAULT, data);
    H5Dclose(d);
    H5Sclose(s);
    H5Fclose(f);
  }
  expect_error([&] { read_volume(bare); }, {"bare.h5: volume: format: attribute missing", "ragruss.volume"});

  // Rewrite a good file's format attribute to a foreign name and its rank to 2-D.
  const fs::path good = dir / "good.h5";
  write_volume(good, pattern_volume<std::uint8_t>(rotated_geometry(2, 2, 2)));
  {
    hid_t f = H5Fopen(good.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    hid_t d = H5Dopen2(f, "volume", H5P_DEFAULT);
    H5Adelete(d, "format");
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, 8);
    hid_t s = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(d, "format", t, s, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, t, "other.x");
    H5Aclose(a);
    H5Sclose(s);
    H5Tclose(t);
    H5Dclose(d);
    H5Fclose(f);
  }
  expect_error([&] { read_volume(good); }, {"good.h5: volume: format: expected \"ragruss.volume\", got \"other.x\""});

  // A chunked dataset declaring 8 GB that was never written: rejected before allocating.
  const fs::path empty = dir / "empty.h5";
  {
    hid_t f = H5Fcreate(empty.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    const hsize_t dims[3] = {2000, 2000, 2000}, chunk[3] = {1, 64, 64};
    hid_t s = H5Screate_simple(3, dims, nullptr);
    hid_t p = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_chunk(p, 3, chunk);
    hid_t d = H5Dcreate2(f, "volume", H5T_STD_U8LE, s, H5P_DEFAULT, p, H5P_DEFAULT);
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, 15);
    hid_t sc = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(d, "format", t, sc, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, t, "ragruss.volume");
    H5Aclose(a);
    const int one = 1;
    a = H5Acreate2(d, "format_version", H5T_STD_I32LE, sc, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, H5T_NATIVE_INT, &one);
    H5Aclose(a);
    const double v3[3] = {1, 1, 1}, zero3[3] = {0, 0, 0}, eye[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    const hsize_t n3 = 3, n9 = 9;
    hid_t s3 = H5Screate_simple(1, &n3, nullptr), s9 = H5Screate_simple(1, &n9, nullptr);
    for (auto [name, values, space] :
         {std::tuple{"spacing_mm", v3, s3}, std::tuple{"origin_mm", zero3, s3}, std::tuple{"direction", eye, s9}}) {
      a = H5Acreate2(d, name, H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT);
      H5Awrite(a, H5T_NATIVE_DOUBLE, values);
      H5Aclose(a);
    }
    H5Sclose(s3);
    H5Sclose(s9);
    H5Sclose(sc);
    H5Tclose(t);
    H5Dclose(d);
    H5Pclose(p);
    H5Sclose(s);
    H5Fclose(f);
  }
  expect_error([&] { read_volume(empty); }, {"empty.h5: volume", "declares 8000000000 bytes", "stores only 0"});
}

}  // namespace
}  // namespace ragruss::volume
