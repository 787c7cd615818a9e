// Independent readers (VTK's vtkMetaImageReader, h5py) see the same voxels and geometry as ragruss.
#include <gtest/gtest.h>

#include <sstream>

#include "ragruss/core/fileio.h"
#include "ragruss/volume/io.h"
#include "support/test_support.h"
#include "volume_test_util.h"

namespace fs = std::filesystem;

namespace ragruss::volume {
namespace {

using testing::pattern_volume;
using testing::rotated_geometry;

// Reads "key v1 v2 ..." lines printed by the Python side.
std::map<std::string, std::vector<double>> parse_report(const std::string& text) {
  std::map<std::string, std::vector<double>> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    std::istringstream ls(line);
    std::string key;
    ls >> key;
    std::vector<double> values;
    for (double x; ls >> x;) values.push_back(x);
    out[key] = values;
  }
  return out;
}

template <class T>
void check_vtk_reads(const fs::path& dir, const std::string& name, bool compress) {
  SCOPED_TRACE(name);
  // VTK's image data has no direction in its MetaImage reader, so this grid is axis-aligned; the
  // direction path is covered by the h5py test and the round trips.
  Geometry g;
  g.size = {7, 5, 4};
  g.spacing_mm = Eigen::Vector3d(0.3, 0.45, 1.25);
  g.origin_mm = Eigen::Vector3d(-12.5, 3.25, 100.0);
  const Volume<T> v = pattern_volume<T>(g);
  WriteOptions opt;
  opt.compress = compress;
  const fs::path mha = dir / (name + ".mha");
  const fs::path raw = dir / (name + ".vtk.bin");
  write_volume(mha, v, opt);
  const std::string script =
      "import vtk, sys\n"
      "from vtk.util.numpy_support import vtk_to_numpy\n"
      "r = vtk.vtkMetaImageReader()\n"
      "r.SetFileName(sys.argv[1])\n"
      "r.Update()\n"
      "im = r.GetOutput()\n"
      "print('dims', *im.GetDimensions())\n"
      "print('spacing', *['%.17g' % x for x in im.GetSpacing()])\n"
      "print('origin', *['%.17g' % x for x in im.GetOrigin()])\n"
      "print('scalar_size', im.GetScalarSize())\n"
      "open(sys.argv[2], 'wb').write(vtk_to_numpy(im.GetPointData().GetScalars()).tobytes())\n";
  test::write_text(dir / "vtk_read.py", script);
  const auto r = test::run_shell("/usr/bin/python3 '" + (dir / "vtk_read.py").string() + "' '" + mha.string() + "' '" +
                                 raw.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto rep = parse_report(r.output);
  EXPECT_EQ(rep.at("dims"), (std::vector<double>{7, 5, 4}));
  EXPECT_EQ(rep.at("spacing"), (std::vector<double>{0.3, 0.45, 1.25}));
  EXPECT_EQ(rep.at("origin"), (std::vector<double>{-12.5, 3.25, 100.0}));
  EXPECT_EQ(rep.at("scalar_size"), (std::vector<double>{double(sizeof(T))}));
  const std::string bytes = read_text_file(raw);
  ASSERT_EQ(bytes.size(), v.voxels.size() * sizeof(T));
  EXPECT_EQ(std::memcmp(bytes.data(), v.voxels.data(), bytes.size()), 0) << "VTK read different voxels";
}

TEST(Interop, VtkReadsOurMetaImage) {
  if (!test::python_has("vtk")) GTEST_SKIP() << "/usr/bin/python3 has no vtk";
  test::TempDir dir;
  check_vtk_reads<std::uint8_t>(dir.path(), "u8_raw", false);
  check_vtk_reads<std::uint8_t>(dir.path(), "u8_zlib", true);
  check_vtk_reads<std::int16_t>(dir.path(), "i16_raw", false);
  check_vtk_reads<std::uint16_t>(dir.path(), "u16_zlib", true);
  check_vtk_reads<float>(dir.path(), "f32_raw", false);
}

TEST(Interop, H5pyReadsOurHdf5Volume) {
  if (!test::python_has("h5py")) GTEST_SKIP() << "/usr/bin/python3 has no h5py";
  test::TempDir dir;
  const auto v = pattern_volume<std::int16_t>(rotated_geometry(7, 5, 4));
  WriteOptions opt;
  opt.compress = true;
  write_volume(dir / "v.h5", v, opt);
  const std::string script =
      "import h5py, sys, numpy as np\n"
      "f = h5py.File(sys.argv[1], 'r')\n"
      "d = f['volume']\n"
      "print('shape', *d.shape)\n"
      "print('itemsize', d.dtype.itemsize, 1 if d.dtype.kind == 'i' else 0)\n"
      "print('format_ok', 1 if d.attrs['format'] == 'ragruss.volume' else 0)\n"
      "print('format_version', int(d.attrs['format_version']))\n"
      "print('spacing', *['%.17g' % x for x in d.attrs['spacing_mm']])\n"
      "print('origin', *['%.17g' % x for x in d.attrs['origin_mm']])\n"
      "print('direction', *['%.17g' % x for x in np.asarray(d.attrs['direction']).ravel()])\n"
      "a = d[()]\n"
      "print('voxel_k3_j2_i5', int(a[3, 2, 5]))\n"
      "open(sys.argv[2], 'wb').write(a.astype('<i2').tobytes())\n";
  test::write_text(dir / "h5_read.py", script);
  const auto r = test::run_shell("/usr/bin/python3 '" + (dir / "h5_read.py").string() + "' '" + (dir / "v.h5").string() +
                                 "' '" + (dir / "h5.bin").string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto rep = parse_report(r.output);
  EXPECT_EQ(rep.at("shape"), (std::vector<double>{4, 5, 7}));
  EXPECT_EQ(rep.at("itemsize"), (std::vector<double>{2, 1}));
  EXPECT_EQ(rep.at("format_ok"), (std::vector<double>{1}));
  EXPECT_EQ(rep.at("format_version"), (std::vector<double>{1}));
  const Geometry& g = v.geometry;
  EXPECT_EQ(rep.at("spacing"), (std::vector<double>{g.spacing_mm[0], g.spacing_mm[1], g.spacing_mm[2]}));
  EXPECT_EQ(rep.at("origin"), (std::vector<double>{g.origin_mm[0], g.origin_mm[1], g.origin_mm[2]}));
  std::vector<double> rows;  // row r = direction of index axis r
  for (int r2 = 0; r2 < 3; ++r2)
    for (int c = 0; c < 3; ++c) rows.push_back(g.direction(c, r2));
  EXPECT_EQ(rep.at("direction"), rows);
  EXPECT_EQ(rep.at("voxel_k3_j2_i5"), (std::vector<double>{double(v.at(5, 2, 3))}));
  const std::string bytes = read_text_file(dir / "h5.bin");
  ASSERT_EQ(bytes.size(), v.voxels.size() * 2);
  EXPECT_EQ(std::memcmp(bytes.data(), v.voxels.data(), bytes.size()), 0);
}

}  // namespace
}  // namespace ragruss::volume
