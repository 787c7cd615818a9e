#include "ragruss/volume/volume.h"

#include <Eigen/Dense>
#include <cmath>

#include "ragruss/core/error.h"

namespace ragruss::volume {

const char* pixel_type_name(PixelType t) {
  switch (t) {
    case PixelType::u8:
      return "uint8";
    case PixelType::i16:
      return "int16";
    case PixelType::u16:
      return "uint16";
    case PixelType::f32:
      return "float32";
  }
  RAGRUSS_ASSERT(false && "unknown PixelType");
  return "";
}

std::size_t pixel_size(PixelType t) {
  switch (t) {
    case PixelType::u8:
      return 1;
    case PixelType::i16:
    case PixelType::u16:
      return 2;
    case PixelType::f32:
      return 4;
  }
  RAGRUSS_ASSERT(false && "unknown PixelType");
  return 0;
}

bool Geometry::same_grid(const Geometry& other, double tolerance) const {
  if (size != other.size) return false;
  return (spacing_mm - other.spacing_mm).cwiseAbs().maxCoeff() <= tolerance &&
         (origin_mm - other.origin_mm).cwiseAbs().maxCoeff() <= tolerance &&
         (direction - other.direction).cwiseAbs().maxCoeff() <= tolerance;
}

void Geometry::validate() const {
  for (int a = 0; a < 3; ++a)
    RAGRUSS_CHECK(size[a] > 0,
                  "size: every axis needs at least one voxel, got " << size[0] << " x " << size[1] << " x " << size[2]);
  for (int a = 0; a < 3; ++a)
    RAGRUSS_CHECK(std::isfinite(spacing_mm[a]) && spacing_mm[a] > 0,
                  "spacing: must be positive, got " << spacing_mm.transpose());
  for (int a = 0; a < 3; ++a)
    RAGRUSS_CHECK(std::isfinite(origin_mm[a]), "origin: must be finite, got " << origin_mm.transpose());
  RAGRUSS_CHECK(direction.allFinite(), "direction: must be finite");
  // Tolerance admits directions written with ~6 significant digits (Slicer, ITK text headers).
  const double err = (direction.transpose() * direction - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  RAGRUSS_CHECK(err <= 1e-4, "direction: not orthonormal (max |D^T D - I| = " << err << ")");
}

template <class T>
float sample_trilinear(const Volume<T>& v, const Eigen::Vector3d& index, float outside) {
  const auto& n = v.geometry.size;
  int base[3];
  double frac[3];
  for (int a = 0; a < 3; ++a) {
    const double x = index[a];
    // Negated comparison so NaN lands outside.
    if (!(x >= 0.0 && x <= n[a] - 1)) return outside;
    int i0 = static_cast<int>(x);
    // The last sample plane is inside: step the base back so the upper corner exists (weight 1 below).
    if (i0 >= n[a] - 1) i0 = n[a] >= 2 ? n[a] - 2 : 0;
    base[a] = i0;
    frac[a] = n[a] >= 2 ? x - i0 : 0.0;
  }
  const std::size_t sy = std::size_t(n[0]), sz = std::size_t(n[0]) * n[1];
  // Upper-corner strides are 0 on a one-voxel axis, so that corner repeats the lower one.
  const std::size_t dx = n[0] >= 2 ? 1 : 0, dy = n[1] >= 2 ? sy : 0, dz = n[2] >= 2 ? sz : 0;
  const T* p = v.voxels.data() + base[2] * sz + base[1] * sy + base[0];
  const double fx = frac[0], fy = frac[1], fz = frac[2];
  const double c00 = p[0] + fx * (double(p[dx]) - p[0]);
  const double c10 = p[dy] + fx * (double(p[dy + dx]) - p[dy]);
  const double c01 = p[dz] + fx * (double(p[dz + dx]) - p[dz]);
  const double c11 = p[dz + dy] + fx * (double(p[dz + dy + dx]) - p[dz + dy]);
  const double c0 = c00 + fy * (c10 - c00);
  const double c1 = c01 + fy * (c11 - c01);
  return static_cast<float>(c0 + fz * (c1 - c0));
}

template float sample_trilinear<std::uint8_t>(const Volume<std::uint8_t>&, const Eigen::Vector3d&, float);
template float sample_trilinear<std::int16_t>(const Volume<std::int16_t>&, const Eigen::Vector3d&, float);
template float sample_trilinear<std::uint16_t>(const Volume<std::uint16_t>&, const Eigen::Vector3d&, float);
template float sample_trilinear<float>(const Volume<float>&, const Eigen::Vector3d&, float);

}  // namespace ragruss::volume
