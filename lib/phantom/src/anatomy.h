#pragma once
// Internal: the sampled anatomy as analytic geometry, evaluated per z slice, and the rasteriser that
// turns one slice window into tissue classes. Public API in ragruss/phantom/phantom.h.
#include <array>
#include <cstdint>
#include <vector>

#include "ragruss/core/rng.h"
#include "ragruss/phantom/options.h"
#include "ragruss/phantom/phantom.h"

namespace ragruss::phantom::detail {

// Tissue classes: finer than the labels (they carry their own echogenicity and attenuation).
enum Tissue : std::uint8_t {
  tBackground = 0,
  tLumen,
  tIntimaMedia,
  tAdventitia,
  tIjv,
  tThyroid,
  tMuscle,
  tSeptum,
  tFat,
  tSkin,
  tBoneCortex,
  tBoneInterior,
  tFascia,
  tGel,  // above the skin (padding for the speckle convolution)
  kTissueCount
};
// Tissue -> Label id.
const std::array<std::uint8_t, kTissueCount>& tissue_labels();

// Child stream keys of Rng(seed, {index}), one per structure.
enum StreamKey : std::uint64_t {
  kStreamVessels = 1,
  kStreamJugular = 2,
  kStreamThyroid = 3,
  kStreamLayers = 4,
  kStreamEcho = 5,
  kStreamAcoustics = 6,
  kStreamTexture = 7,
  kStreamSpeckle = 8,
};

struct Circle {
  double cx = 0, cy = 0, r = 0;
};

// The anatomy in one transverse plane z.
struct SliceGeometry {
  double z_mm = 0;
  double axis_x = 0, axis_y = 0;  // CCA axis (continued above the branch point)
  int circles = 1;                // lumen circles: 1 (CCA) or 2 (ICA, ECA)
  Circle lumen[2];
  double ijv_cx = 0, ijv_cy = 0, ijv_a = 0, ijv_b = 0;  // ellipse centre and semi-axes
  bool thyroid = false;
  double thyroid_cx = 0, thyroid_cy = 0, thyroid_a = 0, thyroid_b = 0;
  bool vertebra = false;
  double vertebra_x = 0, vertebra_y = 0;  // centre of the anterior bony surface
  double longus_cx = 0, longus_cy = 0;
  double fat_wave_z = 0;  // z factor of the fat undulation, [-1, 1]
};

struct Septum {
  double u = 0.5;        // relative depth in the muscle, (0, 1)
  double amplitude = 0;  // relative depth wave amplitude
  double wavelength_mm = 10, phase = 0;
  double gap_wavelength_mm = 10, gap_phase = 0;  // where the septum is interrupted
};

class Anatomy {
 public:
  Anatomy(const PhantomOptions& options, const SubjectParameters& p, std::uint64_t seed, std::size_t index);

  SliceGeometry at(double z_mm) const;
  double bulb_factor(double z_mm) const;
  // Rasterises the window of columns [i0, i0 + width) and rows [j0, j0 + height) (grid indices, may
  // lie outside the grid for padding) of the plane z into tissue classes, row-major (height x width).
  void rasterise(double z_mm, int i0, int j0, int width, int height, std::uint8_t* classes) const;

  const volume::Geometry& geometry() const { return geometry_; }
  const SubjectParameters& parameters() const { return p_; }

 private:
  const PhantomOptions& o_;
  SubjectParameters p_;
  volume::Geometry geometry_;
  double r_cca_ = 0, r_ica_ = 0, r_eca_ = 0, wall_mm_ = 0;
  double tan_ica_ = 0, tan_eca_ = 0, ux_ = 1, uy_ = 0;
  std::vector<Septum> septa_;
};

// Solves the branch point so that the ICA and ECA lumens separate exactly at z_fd; fills
// p.branch_point_z_mm. Throws Error when they never separate.
void solve_branch_point(const PhantomOptions& options, SubjectParameters& p);

}  // namespace ragruss::phantom::detail
