#pragma once
// Volume file I/O: MetaImage (.mha/.mhd, read/write, raw or zlib), NRRD (.nrrd/.nhdr, read, raw or
// gzip) and HDF5 (.h5/.hdf5, read/write). Every reader validates what it reads and throws one
// ragruss::Error naming the file and the header key; declared sizes are checked against the file size
// before anything is allocated, so a corrupt header cannot trigger a giant allocation.
//
// World coordinates are taken as the file states them (no LPS/RAS flip): world point (mm) =
// origin + direction * diag(spacing) * index, as in volume.h.
#include <cstdint>
#include <filesystem>
#include <string>
#include <type_traits>
#include <vector>

#include "ragruss/core/error.h"
#include "ragruss/volume/volume.h"

namespace ragruss::volume {

// A volume whose pixel type is known only at run time (what a file holds).
struct AnyVolume {
  PixelType type = PixelType::u8;
  Geometry geometry;
  std::vector<std::uint8_t> bytes;  // geometry.voxel_count() * pixel_size(type) bytes, host order, i fastest

  template <class T>
  static AnyVolume from(const Volume<T>& v);
  // Exact conversions: to_u8 throws Error when a value is not an integer in [0, 255] (int16 -1, float
  // 0.5); to_f32 is always exact for these pixel types.
  VolumeU8 to_u8() const&;
  VolumeU8 to_u8() &&;  // moves the voxel bytes when the volume already is uint8
  VolumeF32 to_f32() const;
  // Typed view when the pixel type matches T exactly (throws Error otherwise).
  template <class T>
  Volume<T> as() const;
};

// The PixelType of a C++ voxel type (uint8_t, int16_t, uint16_t, float).
template <class T>
constexpr PixelType pixel_type_of() {
  if constexpr (std::is_same_v<T, std::uint8_t>)
    return PixelType::u8;
  else if constexpr (std::is_same_v<T, std::int16_t>)
    return PixelType::i16;
  else if constexpr (std::is_same_v<T, std::uint16_t>)
    return PixelType::u16;
  else {
    static_assert(std::is_same_v<T, float>, "volume pixel types: uint8_t, int16_t, uint16_t, float");
    return PixelType::f32;
  }
}

struct WriteOptions {
  bool compress = false;      // MetaImage: zlib stream (CompressedData = True); HDF5: deflate filter
  int compression_level = 6;  // zlib level, [1, 9]
  // HDF5 only: dataset path inside the file.
  std::string hdf5_dataset = "volume";
};

// ---- dispatch by extension: .mha .mhd .nrrd .nhdr .h5 .hdf5 ----------------------------------
AnyVolume read_volume(const std::filesystem::path& path);
VolumeU8 read_volume_u8(const std::filesystem::path& path);    // read_volume(path).to_u8()
VolumeF32 read_volume_f32(const std::filesystem::path& path);  // read_volume(path).to_f32()
// Writes atomically (temporary + rename; a detached .mhd writes its data file first). NRRD is
// read-only and rejected here.
void write_volume(const std::filesystem::path& path, const AnyVolume& volume, const WriteOptions& options = {});
template <class T>
void write_volume(const std::filesystem::path& path, const Volume<T>& volume, const WriteOptions& options = {}) {
  write_volume(path, with_context(path.string(), [&] { return AnyVolume::from(volume); }), options);
}

// ---- MetaImage -------------------------------------------------------------------------------
// .mha: header and data in one file (ElementDataFile = LOCAL). .mhd: detached data next to the
// header, named <stem>.raw (or <stem>.zraw when compressed).
AnyVolume read_metaimage(const std::filesystem::path& path);
void write_metaimage(const std::filesystem::path& path, const AnyVolume& volume, const WriteOptions& options = {});

// ---- NRRD (read only) --------------------------------------------------------------------------
AnyVolume read_nrrd(const std::filesystem::path& path);

// ---- HDF5 ------------------------------------------------------------------------------------------
// The dataset holds shape (size[2], size[1], size[0]) (C order, so numpy's arr[k, j, i]); attributes
// on the dataset: format = "ragruss.volume", format_version = 1, spacing_mm (3 float64), origin_mm
// (3 float64), direction (3x3 float64, row r = world direction of index axis r, as MetaImage).
inline constexpr const char* kHdf5VolumeFormat = "ragruss.volume";
inline constexpr int kHdf5VolumeFormatVersion = 1;
AnyVolume read_hdf5_volume(const std::filesystem::path& path, const std::string& dataset = "volume");
void write_hdf5_volume(const std::filesystem::path& path, const AnyVolume& volume, const WriteOptions& options = {});

}  // namespace ragruss::volume
