#pragma once
// Helpers for the volume tests: small volumes with distinctive voxels, error-message checks.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <string>

#include "ragruss/core/error.h"
#include "ragruss/volume/io.h"

namespace ragruss::volume::testing {

// A rotated, anisotropic grid with a non-trivial origin.
inline Geometry rotated_geometry(int nx, int ny, int nz) {
  Geometry g;
  g.size = {nx, ny, nz};
  g.spacing_mm = Eigen::Vector3d(0.3, 0.45, 1.25);
  g.origin_mm = Eigen::Vector3d(-12.5, 3.25, 100.0);
  g.direction = (Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(-0.2, Eigen::Vector3d::UnitX()))
                    .toRotationMatrix();
  return g;
}

// Distinct values per voxel that exercise the whole range of T (negative for int16, fractions for float).
template <class T>
Volume<T> pattern_volume(const Geometry& g) {
  Volume<T> v(g);
  for (std::size_t n = 0; n < v.voxels.size(); ++n) {
    if constexpr (std::is_same_v<T, float>) {
      v.voxels[n] = static_cast<float>(std::sin(0.37 * n) * 1000.0 + 0.125);
    } else if constexpr (std::is_same_v<T, std::int16_t>) {
      v.voxels[n] = static_cast<std::int16_t>(static_cast<long>(n * 7919) % 65536 - 32768);
    } else {
      v.voxels[n] = static_cast<T>((n * 2654435761u) >> 7);
    }
  }
  return v;
}

// Runs f, expects a ragruss::Error whose message contains every one of `parts`.
template <class F>
void expect_error(F&& f, std::initializer_list<std::string> parts) {
  try {
    f();
    ADD_FAILURE() << "expected ragruss::Error containing \"" << *parts.begin() << "\"";
  } catch (const Error& e) {
    const std::string msg = e.what();
    for (const auto& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "missing \"" << p << "\" in: " << msg;
  }
}

}  // namespace ragruss::volume::testing
