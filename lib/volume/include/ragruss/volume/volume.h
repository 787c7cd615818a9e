#pragma once
// 3-D scalar grids with physical geometry. World point (mm) = origin + direction * diag(spacing) * index,
// with index (i, j, k) and i the fastest-varying axis in memory. Column c of `direction` is the world
// direction of index axis c (MetaImage's TransformMatrix row c).
#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace ragruss::volume {

enum class PixelType { u8, i16, u16, f32 };
const char* pixel_type_name(PixelType t);  // "uint8", "int16", "uint16", "float32"
std::size_t pixel_size(PixelType t);

struct Geometry {
  std::array<int, 3> size{0, 0, 0};                         // voxels along index axes i, j, k (i fastest)
  Eigen::Vector3d spacing_mm{1.0, 1.0, 1.0};                // > 0
  Eigen::Vector3d origin_mm{0.0, 0.0, 0.0};                 // world position of voxel (0, 0, 0)
  Eigen::Matrix3d direction = Eigen::Matrix3d::Identity();  // orthonormal

  std::size_t voxel_count() const { return std::size_t(size[0]) * size[1] * size[2]; }
  Eigen::Vector3d index_to_world(const Eigen::Vector3d& index) const {
    return origin_mm + direction * spacing_mm.cwiseProduct(index);
  }
  Eigen::Vector3d world_to_index(const Eigen::Vector3d& p_world) const {
    return (direction.transpose() * (p_world - origin_mm)).cwiseQuotient(spacing_mm);
  }
  // Inside the sampled region [0, size-1] on every axis (continuous index).
  bool contains_index(const Eigen::Vector3d& index) const {
    return index.x() >= 0 && index.y() >= 0 && index.z() >= 0 && index.x() <= size[0] - 1 && index.y() <= size[1] - 1 &&
           index.z() <= size[2] - 1;
  }
  bool contains_world(const Eigen::Vector3d& p_world) const { return contains_index(world_to_index(p_world)); }
  // Same size, and spacing/origin/direction within `tolerance`.
  bool same_grid(const Geometry& other, double tolerance = 1e-6) const;
  // Throws ragruss::Error for non-positive size or spacing, or a non-orthonormal direction.
  void validate() const;
};

template <class T>
struct Volume {
  Geometry geometry;
  std::vector<T> voxels;  // geometry.voxel_count() values, i fastest

  Volume() = default;
  explicit Volume(const Geometry& g, T fill = T{}) : geometry(g), voxels(g.voxel_count(), fill) {}
  std::size_t offset(int i, int j, int k) const {
    return (std::size_t(k) * geometry.size[1] + j) * geometry.size[0] + i;
  }
  T& at(int i, int j, int k) { return voxels[offset(i, j, k)]; }
  const T& at(int i, int j, int k) const { return voxels[offset(i, j, k)]; }
};

using VolumeU8 = Volume<std::uint8_t>;
using VolumeF32 = Volume<float>;

// Trilinear interpolation at a continuous index; `outside` when any corner is outside the grid.
template <class T>
float sample_trilinear(const Volume<T>& v, const Eigen::Vector3d& index, float outside = 0.0f);

}  // namespace ragruss::volume
