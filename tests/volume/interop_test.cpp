// Independent readers (VTK's vtkMetaImageReader, h5py) see the same voxels and geometry as ragruss.
#include <gtest/gtest.h>

#include <cstring>
#include <map>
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

// One VTK case: a volume written by ragruss, read back by vtkMetaImageReader in one Python run.
struct VtkCase {
  std::string name;
  std::size_t pixel_bytes = 1;
  std::vector<char> voxels;  // what ragruss wrote, raw bytes
};

template <class T>
VtkCase write_vtk_case(const fs::path& dir, const std::string& name, bool compress) {
  // VTK's MetaImage reader ignores the direction (vtkImageData here is axis-aligned), so this grid is
  // axis-aligned with a non-trivial origin and spacing; directions are covered by the h5py test.
  Geometry g;
  g.size = {7, 5, 4};
  g.spacing_mm = Eigen::Vector3d(0.3, 0.45, 1.25);
  g.origin_mm = Eigen::Vector3d(-12.5, 3.25, 100.0);
  const Volume<T> v = pattern_volume<T>(g);
  WriteOptions opt;
  opt.compress = compress;
  write_volume(dir / (name + ".mha"), v, opt);
  VtkCase c;
  c.name = name;
  c.pixel_bytes = sizeof(T);
  c.voxels.resize(v.voxels.size() * sizeof(T));
  std::memcpy(c.voxels.data(), v.voxels.data(), c.voxels.size());
  return c;
}

TEST(Interop, VtkReadsOurMetaImage) {
  if (!test::python_has("vtk")) GTEST_SKIP() << "/usr/bin/python3 has no vtk";
  test::TempDir dir;
  const std::vector<VtkCase> cases = {write_vtk_case<std::uint8_t>(dir.path(), "u8_raw", false),
                                      write_vtk_case<std::uint8_t>(dir.path(), "u8_zlib", true),
                                      write_vtk_case<std::int16_t>(dir.path(), "i16_raw", false),
                                      write_vtk_case<std::uint16_t>(dir.path(), "u16_zlib", true),
                                      write_vtk_case<float>(dir.path(), "f32_raw", false)};
  const std::string script =
      "import vtk, sys, os\n"
      "from vtk.util.numpy_support import vtk_to_numpy\n"
      "folder = sys.argv[1]\n"
      "for name in sys.argv[2:]:\n"
      "    r = vtk.vtkMetaImageReader()\n"
      "    r.SetFileName(os.path.join(folder, name + '.mha'))\n"
      "    r.Update()\n"
      "    im = r.GetOutput()\n"
      "    print(name + '.dims', *im.GetDimensions())\n"
      "    print(name + '.spacing', *['%.17g' % x for x in im.GetSpacing()])\n"
      "    print(name + '.origin', *['%.17g' % x for x in im.GetOrigin()])\n"
      "    print(name + '.scalar_size', im.GetScalarSize())\n"
      "    open(os.path.join(folder, name + '.vtk.bin'), "
      "'wb').write(vtk_to_numpy(im.GetPointData().GetScalars()).tobytes())\n";
  test::write_text(dir / "vtk_read.py", script);
  std::string args;
  for (const auto& c : cases) args += " " + c.name;
  const auto r =
      test::run_shell("/usr/bin/python3 '" + (dir / "vtk_read.py").string() + "' '" + dir.path().string() + "'" + args);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto rep = parse_report(r.output);
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    ASSERT_TRUE(rep.count(c.name + ".dims")) << r.output;
    EXPECT_EQ(rep.at(c.name + ".dims"), (std::vector<double>{7, 5, 4}));
    EXPECT_EQ(rep.at(c.name + ".spacing"), (std::vector<double>{0.3, 0.45, 1.25}));
    EXPECT_EQ(rep.at(c.name + ".origin"), (std::vector<double>{-12.5, 3.25, 100.0}));
    EXPECT_EQ(rep.at(c.name + ".scalar_size"), (std::vector<double>{double(c.pixel_bytes)}));
    const std::string bytes = read_text_file(dir / (c.name + ".vtk.bin"));
    ASSERT_EQ(bytes.size(), c.voxels.size());
    EXPECT_EQ(std::memcmp(bytes.data(), c.voxels.data(), bytes.size()), 0) << "VTK read different voxels";
  }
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
  const auto r = test::run_shell("/usr/bin/python3 '" + (dir / "h5_read.py").string() + "' '" +
                                 (dir / "v.h5").string() + "' '" + (dir / "h5.bin").string() + "'");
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

namespace ragruss::volume {
namespace {

// The other direction: files written by VTK's vtkMetaImageWriter (detached .mhd + .raw/.zraw).
TEST(Interop, WeReadVtkWrittenMetaImage) {
  if (!test::python_has("vtk")) GTEST_SKIP() << "/usr/bin/python3 has no vtk";
  test::TempDir dir;
  const std::string script =
      "import vtk, sys, os, numpy as np\n"
      "from vtk.util.numpy_support import numpy_to_vtk\n"
      "folder = sys.argv[1]\n"
      "for name, dtype, compress in [('u8', np.uint8, False), ('i16', np.int16, True), ('f32', np.float32, True)]:\n"
      "    a = (np.arange(6 * 5 * 4) * 37 % 251).astype(dtype)\n"
      "    if dtype == np.int16: a = a - 100\n"
      "    if dtype == np.float32: a = a * 0.25\n"
      "    im = vtk.vtkImageData()\n"
      "    im.SetDimensions(6, 5, 4)\n"
      "    im.SetSpacing(0.25, 0.5, 1.5)\n"
      "    im.SetOrigin(-3.0, 7.5, 42.0)\n"
      "    im.GetPointData().SetScalars(numpy_to_vtk(a, deep=1))\n"
      "    w = vtk.vtkMetaImageWriter()\n"
      "    w.SetInputData(im)\n"
      "    w.SetFileName(os.path.join(folder, name + '.mhd'))\n"
      "    w.SetRAWFileName(os.path.join(folder, name + ('.zraw' if compress else '.raw')))\n"
      "    w.SetCompression(compress)\n"
      "    w.Write()\n";
  test::write_text(dir / "vtk_write.py", script);
  const auto r =
      test::run_shell("/usr/bin/python3 '" + (dir / "vtk_write.py").string() + "' '" + dir.path().string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* name : {"u8", "i16", "f32"}) {
    SCOPED_TRACE(name);
    const AnyVolume v = read_volume(dir / (std::string(name) + ".mhd"));
    EXPECT_EQ(v.geometry.size, (std::array<int, 3>{6, 5, 4}));
    EXPECT_EQ(v.geometry.spacing_mm, Eigen::Vector3d(0.25, 0.5, 1.5));
    EXPECT_EQ(v.geometry.origin_mm, Eigen::Vector3d(-3.0, 7.5, 42.0));
    const VolumeF32 f = v.to_f32();
    for (int n = 0; n < 120; ++n) {
      double expect = n * 37 % 251;
      if (std::string(name) == "i16") expect -= 100;
      if (std::string(name) == "f32") expect *= 0.25;
      ASSERT_EQ(f.voxels[n], static_cast<float>(expect)) << "voxel " << n;
    }
  }
  EXPECT_EQ(read_volume(dir / "u8.mhd").type, PixelType::u8);
  EXPECT_EQ(read_volume(dir / "i16.mhd").type, PixelType::i16);
}

}  // namespace
}  // namespace ragruss::volume
