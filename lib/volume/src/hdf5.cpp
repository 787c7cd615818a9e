// HDF5 volumes through the C API, every id owned by an RAII handle (ragruss/h5/handle.h).
#include <hdf5.h>

#include <Eigen/Dense>
#include <cerrno>
#include <cstring>

#include "io_internal.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/write_error.h"
#include "ragruss/h5/handle.h"
#include "ragruss/volume/io.h"

namespace fs = std::filesystem;

namespace ragruss::volume {
namespace {

using h5::Handle;

hid_t native_type(PixelType t) {
  switch (t) {
    case PixelType::u8:
      return H5T_NATIVE_UINT8;
    case PixelType::i16:
      return H5T_NATIVE_INT16;
    case PixelType::u16:
      return H5T_NATIVE_UINT16;
    case PixelType::f32:
      return H5T_NATIVE_FLOAT;
  }
  return H5T_NATIVE_UINT8;
}

hid_t file_type(PixelType t) {
  switch (t) {
    case PixelType::u8:
      return H5T_STD_U8LE;
    case PixelType::i16:
      return H5T_STD_I16LE;
    case PixelType::u16:
      return H5T_STD_U16LE;
    case PixelType::f32:
      return H5T_IEEE_F32LE;
  }
  return H5T_STD_U8LE;
}

void write_string_attr(hid_t obj, const char* name, const std::string& value, const std::string& where) {
  Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type.get(), H5T_VARIABLE);
  H5Tset_cset(type.get(), H5T_CSET_UTF8);
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  Handle attr(H5Acreate2(obj, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  RAGRUSS_CHECK(attr.ok(), where << ": cannot create attribute " << name);
  const char* p = value.c_str();
  checked_write([&] { return H5Awrite(attr.get(), type.get(), &p); },
                [&] { return where + ": cannot write attribute " + name; });
}

void write_doubles_attr(hid_t obj, const char* name, const double* values, int rank, const hsize_t* dims,
                        const std::string& where) {
  Handle space(H5Screate_simple(rank, dims, nullptr), H5Sclose);
  Handle attr(H5Acreate2(obj, name, H5T_IEEE_F64LE, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  RAGRUSS_CHECK(attr.ok(), where << ": cannot create attribute " << name);
  checked_write([&] { return H5Awrite(attr.get(), H5T_NATIVE_DOUBLE, values); },
                [&] { return where + ": cannot write attribute " + name; });
}

void write_int_attr(hid_t obj, const char* name, int value, const std::string& where) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  Handle attr(H5Acreate2(obj, name, H5T_STD_I32LE, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  RAGRUSS_CHECK(attr.ok(), where << ": cannot create attribute " << name);
  checked_write([&] { return H5Awrite(attr.get(), H5T_NATIVE_INT, &value); },
                [&] { return where + ": cannot write attribute " + name; });
}

bool has_attr(hid_t obj, const char* name) { return H5Aexists(obj, name) > 0; }

std::string read_string_attr(hid_t obj, const char* name, const std::string& where) {
  Handle attr(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose);
  RAGRUSS_CHECK(attr.ok(), where << ": " << name << ": attribute missing");
  Handle type(H5Aget_type(attr.get()), H5Tclose);
  RAGRUSS_CHECK(H5Tget_class(type.get()) == H5T_STRING, where << ": " << name << ": expected a string attribute");
  Handle space(H5Aget_space(attr.get()), H5Sclose);
  RAGRUSS_CHECK(H5Sget_simple_extent_npoints(space.get()) == 1, where << ": " << name << ": expected one string");
  if (H5Tis_variable_str(type.get()) > 0) {
    Handle mem(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mem.get(), H5T_VARIABLE);
    H5Tset_cset(mem.get(), H5Tget_cset(type.get()));
    char* p = nullptr;
    RAGRUSS_CHECK(H5Aread(attr.get(), mem.get(), &p) >= 0, where << ": " << name << ": cannot read");
    std::string out = p ? p : "";
    H5free_memory(p);
    return out;
  }
  const std::size_t n = H5Tget_size(type.get());
  RAGRUSS_CHECK(n > 0 && n < (1u << 20), where << ": " << name << ": implausible string size " << n);
  std::string out(n, '\0');
  RAGRUSS_CHECK(H5Aread(attr.get(), type.get(), out.data()) >= 0, where << ": " << name << ": cannot read");
  out.resize(std::strlen(out.c_str()));
  return out;
}

std::vector<double> read_doubles_attr(hid_t obj, const char* name, std::size_t count, const std::string& where) {
  Handle attr(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose);
  RAGRUSS_CHECK(attr.ok(), where << ": " << name << ": attribute missing");
  Handle type(H5Aget_type(attr.get()), H5Tclose);
  const H5T_class_t cls = H5Tget_class(type.get());
  RAGRUSS_CHECK(cls == H5T_FLOAT || cls == H5T_INTEGER, where << ": " << name << ": expected numbers");
  Handle space(H5Aget_space(attr.get()), H5Sclose);
  const hssize_t n = H5Sget_simple_extent_npoints(space.get());
  RAGRUSS_CHECK(n == static_cast<hssize_t>(count),
                where << ": " << name << ": expected " << count << " values, got " << n);
  std::vector<double> out(count);
  RAGRUSS_CHECK(H5Aread(attr.get(), H5T_NATIVE_DOUBLE, out.data()) >= 0, where << ": " << name << ": cannot read");
  for (double v : out) RAGRUSS_CHECK(std::isfinite(v), where << ": " << name << ": values must be finite");
  return out;
}

}  // namespace

void write_hdf5_volume(const fs::path& path, const AnyVolume& volume, const WriteOptions& options) {
  const std::string where = path.string();
  try {
    volume.geometry.validate();
  } catch (const Error& e) {
    RAGRUSS_FAIL(where << ": cannot write: " << e.what());
  }
  const Geometry& g = volume.geometry;
  const std::size_t expected = g.voxel_count() * pixel_size(volume.type);
  RAGRUSS_CHECK(volume.bytes.size() == expected, where << ": cannot write: " << volume.bytes.size()
                                                       << " bytes of voxels, the geometry needs " << expected);
  RAGRUSS_CHECK(!options.hdf5_dataset.empty(), where << ": hdf5_dataset: must not be empty");
  h5::silence_errors();
  write_atomically(path, [&](const fs::path& tmp) {
    Handle file(H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose);
    RAGRUSS_CHECK(file.ok(), where << ": cannot create HDF5 file");
    const hsize_t dims[3] = {hsize_t(g.size[2]), hsize_t(g.size[1]), hsize_t(g.size[0])};
    Handle space(H5Screate_simple(3, dims, nullptr), H5Sclose);
    Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
    if (options.compress) {
      RAGRUSS_CHECK(options.compression_level >= 1 && options.compression_level <= 9,
                    where << ": compression_level: expected [1, 9], got " << options.compression_level);
      // One k-slice per chunk: a reader pulling a few slices decompresses only those.
      const hsize_t chunk[3] = {1, dims[1], dims[2]};
      H5Pset_chunk(dcpl.get(), 3, chunk);
      H5Pset_deflate(dcpl.get(), static_cast<unsigned>(options.compression_level));
    }
    Handle lcpl(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
    H5Pset_create_intermediate_group(lcpl.get(), 1);
    Handle dset(H5Dcreate2(file.get(), options.hdf5_dataset.c_str(), file_type(volume.type), space.get(), lcpl.get(),
                           dcpl.get(), H5P_DEFAULT),
                H5Dclose);
    RAGRUSS_CHECK(dset.ok(), where << ": cannot create dataset \"" << options.hdf5_dataset << "\"");
    checked_write(
        [&] {
          return H5Dwrite(dset.get(), native_type(volume.type), H5S_ALL, H5S_ALL, H5P_DEFAULT, volume.bytes.data());
        },
        [&] { return where + ": cannot write dataset \"" + options.hdf5_dataset + "\""; });
    write_string_attr(dset.get(), "format", kHdf5VolumeFormat, where);
    write_int_attr(dset.get(), "format_version", kHdf5VolumeFormatVersion, where);
    const hsize_t three[1] = {3};
    const hsize_t three_by_three[2] = {3, 3};
    write_doubles_attr(dset.get(), "spacing_mm", g.spacing_mm.data(), 1, three, where);
    write_doubles_attr(dset.get(), "origin_mm", g.origin_mm.data(), 1, three, where);
    double m[9];
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) m[3 * r + c] = g.direction(c, r);  // row r = direction of index axis r
    write_doubles_attr(dset.get(), "direction", m, 2, three_by_three, where);
    dset.reset();
    checked_write([&] { return H5Fflush(file.get(), H5F_SCOPE_GLOBAL); }, [&] { return where + ": cannot flush"; });
  });
}

AnyVolume read_hdf5_volume(const fs::path& path, const std::string& dataset) {
  const std::string where = path.string();
  std::error_code ec;
  RAGRUSS_CHECK_FOUND(fs::exists(path, ec), where << ": file not found");
  h5::silence_errors();
  RAGRUSS_CHECK(H5Fis_hdf5(path.c_str()) > 0, where << ": not an HDF5 file");
  Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  RAGRUSS_CHECK(file.ok(), where << ": cannot open HDF5 file");
  RAGRUSS_CHECK(H5Lexists(file.get(), dataset.c_str(), H5P_DEFAULT) > 0,
                where << ": dataset \"" << dataset << "\" not found");
  Handle dset(H5Dopen2(file.get(), dataset.c_str(), H5P_DEFAULT), H5Dclose);
  RAGRUSS_CHECK(dset.ok(), where << ": " << dataset << ": cannot open dataset");
  const std::string key = where + ": " + dataset;

  RAGRUSS_CHECK(
      has_attr(dset.get(), "format"),
      key << ": format: attribute missing (expected \"" << kHdf5VolumeFormat
          << "\"; write volumes with ragruss, or add format/format_version/spacing_mm/origin_mm/direction attributes)");
  const std::string format = read_string_attr(dset.get(), "format", key);
  RAGRUSS_CHECK(format == kHdf5VolumeFormat, key << ": format: expected \"" << kHdf5VolumeFormat << "\", got \""
                                                 << format << "\" (not a ragruss volume)");
  const auto version = read_doubles_attr(dset.get(), "format_version", 1, key);
  RAGRUSS_CHECK(version[0] == kHdf5VolumeFormatVersion,
                key << ": format_version: version " << version[0] << " is not supported (this ragruss reads version "
                    << kHdf5VolumeFormatVersion << "); rewrite it with this ragruss");

  Handle space(H5Dget_space(dset.get()), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  RAGRUSS_CHECK(rank == 3, key << ": expected a 3-D dataset, got rank " << rank);
  hsize_t dims[3];
  H5Sget_simple_extent_dims(space.get(), dims, nullptr);

  Handle type(H5Dget_type(dset.get()), H5Tclose);
  const H5T_class_t cls = H5Tget_class(type.get());
  const std::size_t size = H5Tget_size(type.get());
  PixelType pt;
  if (cls == H5T_INTEGER && size == 1 && H5Tget_sign(type.get()) == H5T_SGN_NONE)
    pt = PixelType::u8;
  else if (cls == H5T_INTEGER && size == 2 && H5Tget_sign(type.get()) == H5T_SGN_2)
    pt = PixelType::i16;
  else if (cls == H5T_INTEGER && size == 2 && H5Tget_sign(type.get()) == H5T_SGN_NONE)
    pt = PixelType::u16;
  else if (cls == H5T_FLOAT && size == 4)
    pt = PixelType::f32;
  else
    RAGRUSS_FAIL(key << ": unsupported element type (supported: uint8, int16, uint16, float32)");

  const std::array<long long, 3> ijk = {static_cast<long long>(dims[2]), static_cast<long long>(dims[1]),
                                        static_cast<long long>(dims[0])};
  const std::uint64_t bytes = detail::checked_byte_count(ijk, pt, key);

  Geometry g;
  for (int a = 0; a < 3; ++a) g.size[a] = static_cast<int>(ijk[a]);
  const auto spacing = read_doubles_attr(dset.get(), "spacing_mm", 3, key);
  const auto origin = read_doubles_attr(dset.get(), "origin_mm", 3, key);
  const auto m = read_doubles_attr(dset.get(), "direction", 9, key);
  for (int a = 0; a < 3; ++a) {
    RAGRUSS_CHECK(spacing[a] > 0, key << ": spacing_mm: must be positive, got " << spacing[0] << " " << spacing[1]
                                      << " " << spacing[2]);
    g.spacing_mm[a] = spacing[a];
    g.origin_mm[a] = origin[a];
  }
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) g.direction(c, r) = m[3 * r + c];
  const double err = (g.direction.transpose() * g.direction - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  RAGRUSS_CHECK(err <= 1e-4, key << ": direction: not orthonormal (max |D^T D - I| = " << err << ")");

  AnyVolume out;
  out.type = pt;
  out.geometry = g;
  // Stored bytes bound the declared size (deflate cannot beat zlib's ratio), so a corrupt extent
  // cannot trigger a giant allocation; an unwritten dataset stores nothing.
  const hsize_t stored = H5Dget_storage_size(dset.get());
  RAGRUSS_CHECK(bytes / detail::kMaxInflateRatio <= stored,
                key << ": the dataset declares " << bytes << " bytes of voxels but stores only " << stored);
  out.bytes = detail::allocate_bytes(bytes, key);
  RAGRUSS_CHECK(H5Dread(dset.get(), native_type(pt), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.bytes.data()) >= 0,
                key << ": cannot read the voxel data (corrupt or truncated file)");
  return out;
}

}  // namespace ragruss::volume
