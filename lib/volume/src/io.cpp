#include "ragruss/volume/io.h"

#include <cmath>
#include <cstring>

#include "io_internal.h"
#include "ragruss/core/error.h"

namespace ragruss::volume {

template <class T>
AnyVolume AnyVolume::from(const Volume<T>& v) {
  RAGRUSS_CHECK(v.voxels.size() == v.geometry.voxel_count(),
                "volume holds " << v.voxels.size() << " voxels, its geometry needs " << v.geometry.voxel_count());
  AnyVolume a;
  a.type = pixel_type_of<T>();
  a.geometry = v.geometry;
  a.bytes.resize(v.voxels.size() * sizeof(T));
  if (!a.bytes.empty()) std::memcpy(a.bytes.data(), v.voxels.data(), a.bytes.size());
  return a;
}

template <class T>
Volume<T> AnyVolume::as() const {
  RAGRUSS_CHECK(type == pixel_type_of<T>(),
                "expected a " << pixel_type_name(pixel_type_of<T>()) << " volume, got " << pixel_type_name(type));
  RAGRUSS_CHECK(bytes.size() == geometry.voxel_count() * sizeof(T),
                "volume holds " << bytes.size() << " bytes, its geometry needs " << geometry.voxel_count() * sizeof(T));
  Volume<T> v;
  v.geometry = geometry;
  v.voxels.resize(geometry.voxel_count());
  if (!bytes.empty()) std::memcpy(v.voxels.data(), bytes.data(), bytes.size());
  return v;
}

namespace {
template <class S, class F>
void for_each_value(const std::vector<std::uint8_t>& bytes, F&& f) {
  const std::size_t n = bytes.size() / sizeof(S);
  for (std::size_t i = 0; i < n; ++i) {
    S s;
    std::memcpy(&s, bytes.data() + i * sizeof(S), sizeof(S));
    f(i, s);
  }
}
}  // namespace

VolumeU8 AnyVolume::to_u8() && {
  if (type != PixelType::u8) return static_cast<const AnyVolume&>(*this).to_u8();
  RAGRUSS_CHECK(bytes.size() == geometry.voxel_count(),
                "volume holds " << bytes.size() << " bytes, its geometry needs " << geometry.voxel_count());
  VolumeU8 v;
  v.geometry = geometry;
  v.voxels = std::move(bytes);
  return v;
}

VolumeU8 AnyVolume::to_u8() const& {
  if (type == PixelType::u8) return as<std::uint8_t>();
  RAGRUSS_CHECK(
      bytes.size() == geometry.voxel_count() * pixel_size(type),
      "volume holds " << bytes.size() << " bytes, its geometry needs " << geometry.voxel_count() * pixel_size(type));
  VolumeU8 v;
  v.geometry = geometry;
  v.voxels.resize(geometry.voxel_count());
  auto put = [&](std::size_t i, double x) {
    RAGRUSS_CHECK(x >= 0 && x <= 255 && std::floor(x) == x,
                  "cannot convert the " << pixel_type_name(type) << " volume to uint8 without loss: voxel " << i
                                        << " holds " << x);
    v.voxels[i] = static_cast<std::uint8_t>(x);
  };
  switch (type) {
    case PixelType::i16:
      for_each_value<std::int16_t>(bytes, put);
      break;
    case PixelType::u16:
      for_each_value<std::uint16_t>(bytes, put);
      break;
    case PixelType::f32:
      for_each_value<float>(bytes, put);
      break;
    case PixelType::u8:
      break;
  }
  return v;
}

VolumeF32 AnyVolume::to_f32() const {
  if (type == PixelType::f32) return as<float>();
  RAGRUSS_CHECK(
      bytes.size() == geometry.voxel_count() * pixel_size(type),
      "volume holds " << bytes.size() << " bytes, its geometry needs " << geometry.voxel_count() * pixel_size(type));
  VolumeF32 v;
  v.geometry = geometry;
  v.voxels.resize(geometry.voxel_count());
  auto put = [&](std::size_t i, auto x) { v.voxels[i] = static_cast<float>(x); };
  switch (type) {
    case PixelType::u8:
      for (std::size_t i = 0; i < bytes.size(); ++i) v.voxels[i] = bytes[i];
      break;
    case PixelType::i16:
      for_each_value<std::int16_t>(bytes, put);
      break;
    case PixelType::u16:
      for_each_value<std::uint16_t>(bytes, put);
      break;
    case PixelType::f32:
      break;
  }
  return v;
}

#define RAGRUSS_VOLUME_INSTANTIATE(T)                      \
  template AnyVolume AnyVolume::from<T>(const Volume<T>&); \
  template Volume<T> AnyVolume::as<T>() const;
RAGRUSS_VOLUME_INSTANTIATE(std::uint8_t)
RAGRUSS_VOLUME_INSTANTIATE(std::int16_t)
RAGRUSS_VOLUME_INSTANTIATE(std::uint16_t)
RAGRUSS_VOLUME_INSTANTIATE(float)
#undef RAGRUSS_VOLUME_INSTANTIATE

namespace {
enum class Format { metaimage, nrrd, hdf5 };
Format format_of(const std::filesystem::path& path) {
  const std::string e = detail::lower_extension(path);
  if (e == ".mha" || e == ".mhd") return Format::metaimage;
  if (e == ".nrrd" || e == ".nhdr") return Format::nrrd;
  if (e == ".h5" || e == ".hdf5") return Format::hdf5;
  RAGRUSS_FAIL(path.string() << ": unknown volume format \"" << e
                             << "\" (expected .mha, .mhd, .nrrd, .nhdr, .h5 or .hdf5)");
}
}  // namespace

AnyVolume read_volume(const std::filesystem::path& path) {
  switch (format_of(path)) {
    case Format::metaimage:
      return read_metaimage(path);
    case Format::nrrd:
      return read_nrrd(path);
    case Format::hdf5:
      return read_hdf5_volume(path);
  }
  RAGRUSS_ASSERT(false);
  return {};
}

VolumeU8 read_volume_u8(const std::filesystem::path& path) {
  AnyVolume any = read_volume(path);
  return with_context(path.string(), [&] { return std::move(any).to_u8(); });
}

VolumeF32 read_volume_f32(const std::filesystem::path& path) { return read_volume(path).to_f32(); }

void write_volume(const std::filesystem::path& path, const AnyVolume& volume, const WriteOptions& options) {
  switch (format_of(path)) {
    case Format::metaimage:
      return write_metaimage(path, volume, options);
    case Format::nrrd:
      RAGRUSS_FAIL(path.string() << ": NRRD is read-only in ragruss; write .mha, .mhd or .h5");
    case Format::hdf5:
      return write_hdf5_volume(path, volume, options);
  }
}

}  // namespace ragruss::volume
